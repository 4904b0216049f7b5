# A straight line east at 1 m/s with a 0.1 m/s current across it (flowing north).
name: line-cross-current
description: >-
  Straight line along +x at 1 m/s with a steady 0.1 m/s cross current (towards +y); the paper's
  sinusoidal disturbance and 20 % hydrodynamic uncertainty.
vehicle: {delta_cd: 0.2}
initial: {yaw_deg: 0.0}
reference:
  shape: straight_line
  parameters: {start_m: [0.0, 0.0, 0.0], direction: [1.0, 0.0, 0.0], speed_m_s: 1.0}
disturbance: {current_velocity_m_s: [0.0, 0.1, 0.0]}
simulation: {duration_s: 100.0}
# No design knobs: the speed schedule, speed cells, state boxes, water track, covered
# current-estimate error and trigger threshold follow from the mission (docs/design.md section 14).
