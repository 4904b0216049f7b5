"""Guidance (paper Fig. 2, "LMPC guidance"): from the reference path to the speed command ``v_d``.

- :mod:`.lmpc`: the paper's kinematic LMPC (eqs. 26–30), :class:`~.lmpc.LmpcGuidance`;
- :mod:`.lmpc_prediction`: the LMPC's condensed prediction and cost (eqs. 24–26), pure functions;
- :mod:`.lmpc_program`: the LMPC's QP — constraints (27)–(28), the Drake program and its solver chain;
- :mod:`.path_guidance`: the underactuated path guidance, :class:`~.path_guidance.UnderactuatedGuidance`;
- :mod:`.path_prediction`: its prediction model of the path-frame errors (numpy path);
- :mod:`.path_qp`: its QP — cost, integral states, pitch rows and the Drake program;
- :mod:`.command_limits`: its command box and the vehicle's capability limits;
- :mod:`.catch_up`: its catch-up reference from the past reference samples;
- :mod:`.compiled_update` and :mod:`.kernels`: its compiled per-step update.

May import :mod:`auv_drake.model`, :mod:`auv_drake.control.config`, :mod:`auv_drake.control.active_set`,
:mod:`auv_drake.control.solvers` (the shared solver chain), :mod:`auv_drake.control.statistics` and
:mod:`auv_drake.control.memory`; must not import ``control.tube`` (the guidance does not know
the tubes), the synthesis or :mod:`auv_drake.systems`. Re-exports nothing.
"""
