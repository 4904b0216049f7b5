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
# The channels see the velocity through the water: with 0.1 m/s of current the surge speed through
# the water spans the path speed ± 0.1 m/s (0.9-1.1 m/s). The synthesis schedules heading and depth
# over [speed_min - 0.1, speed_max + 0.1] = 0.78-1.26 m/s: that span plus the surge tube and, below,
# the room for the steady surge offset of a vehicle with less drag than modelled: with 0.84 at the
# bottom a following current at delta_CD = -0.29 pinned the surge nominal at the window's lower edge
# and the vehicle ran ahead of the path at 2.5 mm/s.
synthesis: {speed_min: 0.88, speed_max: 1.16}
