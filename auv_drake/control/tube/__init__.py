"""Tube control (paper Fig. 2, "event trigger" and "tube MPC"): the per-channel tube MPC and its trigger.

- :mod:`.tube_controller`: :class:`~.tube_controller.TubeController`, the three channel OCPs plus
  the ancillary feedback ``ū + K z`` (Algorithm 2), composed of
  :mod:`.speed_cells` (:class:`~.speed_cells.SpeedCells`: one certificate per cell of the surge
  schedule, ``docs/design.md`` §11.1), :mod:`.channel_pass` (the pass over the channels shared by
  the step and the trial solve), :mod:`.tube_memory` (the memory vector) and :mod:`.step_info`
  (:class:`~.step_info.TubeStepInfo`, what a step reports);
- :mod:`.trigger`: the event trigger (:class:`~.trigger.EventTrigger`) and the modes
  (:class:`~.trigger.TubeMode`);
- :mod:`.channel_ocp`: the condensed channel QP (eqs. 13–15, 38) with its plan and step, on
  :mod:`.channel_qp` (the QP built once: the parts in :mod:`.ocp`, the injected assembler and the
  bounds of every mode).

May import :mod:`auv_drake.model`, the synthesis results (:mod:`auv_drake.synthesis.results`: the
certified tubes it runs on), and the shared :mod:`auv_drake.control.config`,
:mod:`~auv_drake.control.statistics`, :mod:`~auv_drake.control.active_set` and
:mod:`~auv_drake.control.memory`; not ``control.guidance`` (the speed command arrives as an input),
not the synthesis algorithms, not :mod:`auv_drake.systems`. Re-exports nothing.
"""
