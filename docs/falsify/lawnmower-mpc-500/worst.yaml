# Worst case found by: auv-drake falsify --scenario lawnmower --controller mpc --budget 500 --seed 0 --duration 80 --workers 1
# evaluation 410, margin -0.2843 (depth w at t = 2.70 s).
# Rerun: auv-drake compare --scenario worst.yaml --duration 80 --controllers mpc
# (the design is that of 'lawnmower': the plant's delta_cd, disturbance and current are in
#  the plant section, which the synthesis does not read; see falsify.md).
name: lawnmower-worst-mpc
description: Lawn-mower survey of 60 m legs joined by 25 m-radius semicircles, the path speed stepping between 1.1
  and 0.8 m/s every 15 s (surge-command changes for the event trigger); the paper's sinusoidal disturbance and 20
  % hydrodynamic uncertainty.
vehicle: {data: remus100, delta_cd: 0.2, design_uncertainty: 0.2}
plant:
  data: null
  delta_cd: -0.1712405631589115
  disturbance_scale: 1.0
  disturbance:
    amplitude: [1.007047182441224, 0.21870406097118733, 0.4705656888776408, 0.03153275234747077, 0.09054626728106481]
    angular_frequency_rad_s: [0.2710669548351365, 1.5429725276058899, 0.22344584435857856, 0.22344584435857856,
      1.5429725276058899]
    phase_rad: [3.8363610562119628, 3.5960531963905327, 1.5061080069221606, 1.5061080069221606, 3.5960531963905327]
    bias: [0.0, 0.0, 0.0, 0.0, 0.0]
    scale: 1.0
    scale_to_certified: false
    current_velocity_m_s: [0.0, 0.0, 0.0]
actuators: {surge_force_n: 15.0, surge_force_rate_n: 2.0, rudder_deg: 20.0, rudder_rate_deg: 5.0, stern_deg: 14.0,
  stern_rate_deg: 5.0}
initial:
  position_m: [-0.08111516008444744, -0.020815260213541853, 0.258878252702712]
  pitch_deg: 0.8555042202802423
  yaw_deg: 1.3326077679344888
  velocity: [0.1, 0.0, 0.0, 0.0, 0.0]
reference:
  shape: lawnmower
  parameters:
    leg_length_m: 60.0
    turn_radius_m: 25.0
    speeds_m_s: [1.1, 0.8]
    speed_switch_period_s: 15.0
  surge_speed: path
  constant_surge_speed: 1.0
disturbance:
  amplitude: [1.25, 0.785, 0.485, 0.0325, 0.325]
  angular_frequency_rad_s: [1.0, 1.0, 1.0, 1.0, 1.0]
  phase_rad: [0.0, 0.0, 0.0, 0.0, 0.0]
  bias: [0.0, 0.0, 0.0, 0.0, 0.0]
  scale: 1.0
  scale_to_certified: false
  current_velocity_m_s: [0.0, 0.0, 0.0]
simulation: {duration_s: 100.0, control_period_s: 0.05, log_period_s: 0.05, integrator_accuracy: 1.0e-06, tracking_phase_start_s: 10.0,
  steady_phase_start_s: 30.0, acquisition_threshold_m: 0.1, steady_after_acquisition_s: 10.0, lost_path_cross_track_m: 1.0,
  reached_course_error_max_deg: 15.0}
guidance:
  horizon: 4
  Q_eta: [10.0, 19.2, 5.2, 20.5, 25.5]
  P_eta: [10.0, 19.2, 5.2, 20.5, 25.5]
  Q_us: 5.0
  P_us: 5.0
  R_v: [2.0, 0.3, 5.0, 2.0, 5.0]
  increment_max: [0.2, 0.01, 0.01, 0.03, 0.05]
  speed_min: [0.0, -0.06, -0.01, -0.03, -0.08]
  speed_max: [1.2, 0.06, 0.01, 0.03, 0.08]
  jacobian: current_pose
  pose_feedback: measured
  solver: clarabel
  active_set: true
  model: underactuated
  underactuated:
    prediction_period_s: 0.5
    move_blocks: [1, 1, 2, 3, 5]
    Q_position: [10.0, 30.0, 30.0]
    Q_attitude: [10.0, 10.0]
    terminal_weight: 5.0
    R_command: [0.5, 10.0, 10.0]
    R_move: [0.5, 5.0, 5.0]
    integral_gain: 0.1
    integral_limit_m: 0.5
    integral_error_limit_m: 0.25
    response_time_s: [0.5, 1.0, 1.0]
    integral_tracking_tolerance: [0.05, 0.02, 0.02]
    integral_pitch_margin_deg: 0.25
    crab_linearisation_margin_deg: 5.0
    surge_command_max: 1.15
    pitch_max_deg: 4.0
    turn_rudder_fraction: 0.75
    turn_box_fraction: 0.8
    along_track_error_max_m: 1.5
    catch_up_release_m: 0.05
    approach_error_max_m: 3.0
    catch_up_history_s: 40.0
    acquired_error_max_m: 0.25
    acquired_course_error_max_deg: 5.0
controllers:
  surge:
    horizon: 5
    Q: [200.0]
    R_increment: 0.5
    terminal_penalty: 1000.0
    terminal_weight_scale: 1.0
    terminal_facets: 8
    sqp_iterations: 1
    flexible_initial_level: measured
    relax_input_rows: true
    solver: {primary: clarabel, fallback: osqp, active_set: true, osqp_max_iter: 400, osqp_eps: 1.0e-06, osqp_polishing: true}
  heading:
    horizon: 9
    Q: [190.5, 1800.0]
    R_increment: 5.0
    terminal_penalty: 1000.0
    terminal_weight_scale: 1.0
    terminal_facets: 8
    sqp_iterations: 1
    flexible_initial_level: measured
    relax_input_rows: true
    solver: {primary: clarabel, fallback: osqp, active_set: true, osqp_max_iter: 400, osqp_eps: 1.0e-06, osqp_polishing: true}
  depth:
    horizon: 9
    Q: [250.0, 550.0]
    R_increment: 5.0
    terminal_penalty: 1000.0
    terminal_weight_scale: 1.0
    terminal_facets: 8
    sqp_iterations: 1
    flexible_initial_level: measured
    relax_input_rows: true
    solver: {primary: clarabel, fallback: osqp, active_set: true, osqp_max_iter: 400, osqp_eps: 1.0e-06, osqp_polishing: true}
  trigger_surge_step: 0.008065711556829036
  trigger_acceleration_share: 0.4
  rate_saturation: false
  hold_speed_range: true
synthesis:
  mode: auto
  bound_scale: 1.0
  speed_min: null
  speed_max: null
  speed_schedule_m_s: [0.7, 1.2]
  speed_margin_below_m_s: 0.1
  speed_margin_above_m_s: 0.1
  surge_state_min: 0.0
  surge_state_max: 1.2
  heading_state_max: null
  depth_state_max: null
  heading_state_box: [0.08, 0.18]
  depth_state_box: [0.02, 0.07]
  state_box_scales: [1.0, 0.85, 0.7]
  surge_need_speed: [0.7999999999999999, 1.1000000000000003]
  surge_need_force_n: 4.0
  surge_need_rate_n: 0.2
  heading_need_state: [0.025, 0.055]
  heading_need_rudder_deg: 5.0
  heading_need_rate_deg: 0.5
  depth_need_state: [0.005, 0.01]
  depth_need_stern_deg: 3.0
  depth_need_rate_deg: 0.5
  path_need_margin: 1.1
  pitch_max_deg: 30.0
  speed_cells: null
  speed_cells_max: 6
  speed_cell_min_gain: 0.02
  speed_cell_margin_m_s: 0.01
  speed_hold: predicted
  surge_accel_max: 0.5
  sampled_bound_margin: 1.02
  path_speed: []
  disturbance_structure: direction
  nominal_box: rigid
  current_estimate_error_m_s: 0.02
  water_track_error_sigmas: 5.0
  estimate_error_without_water_track_m_s: 0.02
  lambda_min: 0.05
  lambda_max: 20.0
  lambda_grid: 7
  lambda_refine: 5
  forms: [vertex, lipschitz]
  input_weights: [0.6, 0.3, 0.15]
  fixed_point_iterations: 5
  paper_rho: 0.5
  paper_c_delta_u: 0.01
  paper_a: [0.2, 0.1, 0.05]
  terminal_shrink: 0.9
open_loop: {surge_force_n: 10.0, rudder_deg: 0.0, stern_deg: 0.0}
faults:
  nan_measurement_times_s: []
  nan_measurement_duration_s: 0.05
ilos_pid: {lookahead_m: 2.0, integral_gain_m_s: 0.6, vertical_lookahead_m: 2.0, vertical_integral_gain_m_s: 0.6,
  max_crab_deg: 30.0, max_approach_deg: 20.0, heading_kp: 8.0, heading_ki: 2.0, heading_kd: 4.0, max_turn_rate_deg_s: 10.0,
  pitch_kp: 8.0, pitch_ki: 2.0, pitch_kd: 4.0, max_pitch_rate_deg_s: 5.0, fin_integral_limit_deg: 10.0, turn_feedforward: true,
  along_track_gain: 1.0, along_track_speed_limit_m_s: 0.5, surge_kp: 100.0, surge_ki: 20.0, surge_integral_limit_n: 5.0,
  schedule_speed_m_s: 1.0, schedule_min_speed_m_s: 0.5, state_box_margin: 0.2}
estimator:
  enabled: true
  initial_current_m_s: [0.0, 0.0, 0.0]
  initial_current_std_m_s: [0.3, 0.3, 0.1]
  current_random_walk_m_s: [0.0007, 0.0007, 0.0005]
  force_noise_std: [1.0, 2.0, 1.2, 0.1, 0.8]
  force_bias_random_walk: [0.0, 0.0, 0.0, 0.0, 0.0]
  initial_force_bias_std: [0.0, 0.0, 0.0, 0.0, 0.0]
  velocity_noise_std: [0.001, 0.001, 0.001, 0.0001, 0.0001]
  update_along_body: true
  initial_hydrodynamic_scale_std: 0.3
  hydrodynamic_scale_random_walk: 0.001
  current_speed_max_m_s: 0.0
  water_track: false
  water_track_noise_std_m_s: 0.002
  water_track_current_random_walk_m_s: [0.0001, 0.0001, 0.0001]
  water_track_seed: 0
sensors:
  dvl: {enabled: false, noise_std_m_s: 0.003, scale_bias: 0.002, dropout_probability: 0.0, delay: false, seed: 101,
    averaging_time_s: 0.0}
  ahrs: {enabled: false, pitch_noise_deg: 0.1, heading_noise_deg: 0.1, rate_noise_deg_s: 0.05, pitch_bias_deg: 0.0,
    heading_bias_deg: 0.0, rate_bias_deg_s: 0.0, delay: false, seed: 102}
  depth: {enabled: false, noise_std_m: 0.01, bias_m: 0.0, delay: false, seed: 103}
  navigation: {enabled: false, depth_time_constant_s: 0.5}
  water_track: {scale_bias: 0.0, dropout_probability: 0.0}
