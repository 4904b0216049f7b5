"""The online controllers: plain, deterministic Python objects the Drake systems of
:mod:`auv_drake.systems` step once per control period. One folder per block of the paper's Fig. 2:

- :mod:`.guidance`: the kinematic LMPC of the paper (``lmpc``) and the underactuated path guidance
  (``path_guidance``) that turn the reference path into the speed command ``v_d``;
- :mod:`.tube`: the tube controller (``tube_controller``, with its speed cells), the event trigger
  (``trigger``), the channel OCP (``channel_ocp``) and its parts (``ocp/``);
- :mod:`.estimation`: the ocean-current EKF (``current_estimator``) and its parameters
  (``estimator_config``);
- :mod:`.baselines`: the ILOS guidance with PID autopilots (``ilos_pid``) and its gains
  (``ilos_pid_config``), compared against but not part of the paper's architecture.

Shared at this level (used by more than one folder):

- :mod:`.config`: the parameter dataclasses of the guidance and the tube controllers (one scenario
  file section each; the estimator's and the baseline's are in their folders);
- :mod:`.statistics`: counters and timing samples (the tube controller, the channel OCPs and the
  systems of :mod:`auv_drake.systems` write to it);
- :mod:`.active_set`: the exact active-set warm start, used by both the LMPC (guidance) and the
  channel QPs (tube), so it belongs to neither folder;
- :mod:`.memory`: :class:`~.memory.MemoryLayout`, the named layout of every object's flat memory
  vector (the Drake discrete state).

Import rules: nothing in ``control/`` imports :mod:`auv_drake.systems` (the systems wrap these
objects, not the other way round); the folders import :mod:`auv_drake.model`, :mod:`auv_drake.config`
and the shared modules above; only ``tube/`` imports the synthesis results
(:mod:`auv_drake.synthesis.results`); no folder imports another (``guidance/`` does not import
``tube/``, and so on).

Test and benchmark helpers are not here: ``flexible_nlp`` (eq. 38 written out), ``stand_in``
(made-up tubes) and ``timing`` (the solver comparison) live in :mod:`auv_drake.bench`.

Decisions: this package re-exports nothing — import from the module that defines a name (e.g.
``from auv_drake.control.tube.tube_controller import TubeController``), so that a name has one
path and importing one controller does not load (or compile) the others. The old flat module paths
(``auv_drake.control.lmpc`` …) are gone without compatibility shims: the project is pre-1.0.
"""
