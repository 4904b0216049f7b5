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
# The heading and depth certificates hold for a measured surge speed in their speed range; the
# legs at 0.8 m/s need it to reach below 0.8 (the surge nominal is held inside the range minus the
# surge tube, docs/design.md section 9), and the surge need covers both speeds.
synthesis: {speed_min: 0.74, speed_max: 1.16, surge_need_speed: [0.78, 1.12], heading_state_max: [0.06, 0.15]}
# Down to 0.74 m/s the fins have 45 % less authority than at 1 m/s: the default heading box
# (|v| <= 0.07 m/s, |r| <= 0.16 rad/s) certifies 0.755 of this survey's heading bound at
# delta_CD = 0.2 and nothing at 0.3 (the design uncertainty of the Monte Carlo campaigns); the
# tighter (0.06, 0.15) certifies 0.92 and 0.70 with the same tracking (0.137 m over 300 s).
# docs/decisions-synthesis.md, "Heading state box".
# The event trigger sees the guidance's surge-command change per step. The underactuated guidance
# ramps the command: on the cruise legs it changes by < 0.006 m/s per step (90th percentile), around
# a speed step by 0.01-0.04 m/s per step; the paper's 0.05 (a command that jumps) never fires here.
# 0.008 m/s per step (a commanded acceleration of 0.16 m/s^2) separates the two.
controllers: {trigger_surge_step: 0.008}
