# A helix in a steady 0.1 m/s current flowing east: the vehicle crabs into it all round the turn.
# Radius 30 m: with the current, a 20 m turn at 1 m/s over ground needs up to 0.0556 rad/s of yaw
# rate through the water, the whole of the rigid tube's nominal yaw-rate room (|r| <= 0.0569).
name: helix-current
description: >-
  Helix of radius 30 m at 1 m/s, descending 0.02 m/s, in a steady 0.1 m/s eastward current; the
  paper's sinusoidal disturbance and 20 % hydrodynamic uncertainty.
vehicle: {delta_cd: 0.2}
initial: {yaw_deg: 0.0}
reference:
  shape: helix
  parameters: {center_m: [0.0, 30.0, 0.0], radius_m: 30.0, angular_rate_rad_s: 0.033333333, descent_rate_m_s: 0.02}
disturbance: {current_velocity_m_s: [0.1, 0.0, 0.0]}
simulation: {duration_s: 100.0}
# The channels see the velocity through the water: with 0.1 m/s of current the surge speed through
# the water spans the path speed ± 0.1 m/s (0.9-1.1 m/s). The synthesis schedules heading and depth
# over [speed_min - 0.1, speed_max + 0.1] = 0.78-1.26 m/s: that span plus the surge tube and, below,
# the room for the steady surge offset of a vehicle with less drag than modelled: with 0.84 at the
# bottom a following current at delta_CD = -0.29 pinned the surge nominal at the window's lower edge
# and the vehicle ran ahead of the path at 2.5 mm/s.
# The estimator fuses the DVL's water track (velocity through the water, 2 mm/s noise per sample):
# the whole current is then observable, on straight legs too, and its estimate stays within 1 mm/s
# of the truth in every body component from the first second on (0.79 mm/s at most). The synthesis
# covers that error, and splits the schedule into five overlapping speed cells with their own
# heading and depth tubes: one certificate over 0.78-1.26 m/s certifies 0.36 of the bound in heading,
# the cells 0.91-1.0 (docs/design.md section 11.1).
estimator: {water_track: true}
synthesis: {speed_min: 0.88, speed_max: 1.16, speed_cells: 5, current_estimate_error_m_s: 0.001}
