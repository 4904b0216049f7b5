# A lawn-mower survey: 60 m legs, 25 m turns, the speed stepping 1.1 <-> 0.8 m/s every 15 s.
name: lawnmower
description: >-
  Lawn-mower survey of 60 m legs joined by 25 m-radius semicircles, the path speed stepping between
  1.1 and 0.8 m/s every 15 s (surge-command changes for the event trigger); the paper's sinusoidal
  disturbance and 20 % hydrodynamic uncertainty.
vehicle: {delta_cd: 0.2}
initial: {yaw_deg: 0.0}
reference:
  shape: lawnmower
  parameters: {leg_length_m: 60.0, turn_radius_m: 25.0, speeds_m_s: [1.1, 0.8], speed_switch_period_s: 15.0}
simulation: {duration_s: 100.0}
# No design knobs: the speed schedule, speed cells, state boxes, water track, covered
# current-estimate error and trigger threshold follow from the mission (docs/design.md section 14).
