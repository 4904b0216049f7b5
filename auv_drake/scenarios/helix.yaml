# A descending helix: radius 20 m at 1 m/s (0.05 rad/s), 0.02 m/s descent; paper disturbance and uncertainty.
name: helix
description: >-
  Helix of radius 20 m flown at 1 m/s, descending 0.02 m/s, no current; the paper's sinusoidal
  disturbance and 20 % hydrodynamic uncertainty.
vehicle: {delta_cd: 0.2}
initial: {yaw_deg: 0.0}
reference:
  shape: helix
  parameters: {center_m: [0.0, 20.0, 0.0], radius_m: 20.0, angular_rate_rad_s: 0.05, descent_rate_m_s: 0.02}
simulation: {duration_s: 100.0}
