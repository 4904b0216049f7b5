"""Baselines: controllers compared against the paper's, not part of its architecture.

- :mod:`.ilos_pid`: :class:`~.ilos_pid.IlosPid`, integral LOS guidance with PID autopilots (the
  ``ilos-pid`` controller of ``auv-drake compare``), composed of the laws in :mod:`.ilos_laws`
  (path-frame errors, integral LOS, rate commands, feed-forwards, actuator limits);
- :mod:`.ilos_pid_config`: :class:`~.ilos_pid_config.IlosPidConfig`, its gains (the scenario's
  ``ilos_pid`` section).

May import :mod:`auv_drake.model`, :mod:`auv_drake.config`, :mod:`auv_drake.control.config` and
:mod:`auv_drake.control.memory`; not the other control folders, the synthesis or
:mod:`auv_drake.systems`. Re-exports nothing.
"""
