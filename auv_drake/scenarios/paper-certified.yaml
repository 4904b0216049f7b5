# The paper's experiment with the disturbance scaled down to the largest fraction for which the offline
# synthesis certifies the whole mismatch bound in every channel: the tube's guarantee applies.
# Identical to paper.yaml when the paper's disturbance is certified at full scale.
# Only what differs from the dataclass defaults needs to be listed; the values below are written out
# so that the file documents the experiment.
name: paper-certified
description: >-
  Paper scenario with tau_d scaled to the certified fraction.
  Sinusoidal path of eq. (41), sinusoidal disturbance tau_d = (1.25, 0.785, 0.485, 0.0325, 0.325) sin t,
  20 % uncertainty on the hydrodynamic terms of the true plant, T = 0.05 s, 100 s.
vehicle:
  data: remus100
  delta_cd: 0.2
initial:
  position_m: [0.0, 0.0, 0.0]
  pitch_deg: 0.0
  yaw_deg: 27.0
  velocity: [0.1, 0.0, 0.0, 0.0, 0.0]
reference:
  shape: paper_sine
  parameters: {forward_speed_m_s: 1.0, amplitude_m: 5.0, angular_frequency_rad_s: 0.1, descent_rate_m_s: 0.01}
  surge_speed: path        # the path's own speed; 'constant' is the paper's literal u_sr = 1
disturbance:
  amplitude: [1.25, 0.785, 0.485, 0.0325, 0.325]
  angular_frequency_rad_s: [1.0, 1.0, 1.0, 1.0, 1.0]
  scale: 1.0
  scale_to_certified: true
simulation:
  duration_s: 100.0
  control_period_s: 0.05
