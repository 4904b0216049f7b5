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
# No design knobs: the speed schedule, speed cells, state boxes, water track, covered
# current-estimate error and trigger threshold follow from the mission (docs/design.md section 14).
