"""The parts of the channel OCP, composed by :class:`auv_drake.control.tube.channel_ocp.ChannelOcp`.

- :mod:`.condenser`: linearised ZOH prediction model and condensing (eqs. 12, 15);
- :mod:`.bounds`: per-stage bounds, one provider per mode — ``startup`` (eq. 3), ``rigid``
  (eq. 14), ``flexible`` (eqs. 38–39);
- :mod:`.cost`: the tracking cost and its steady-state target (eqs. 13, 37);
- :mod:`.layout`: the stacked rows of the QP and the terminal polytope;
- :mod:`.solvers`: the solver chain (active set → Clarabel → OSQP → shifted plan);
- :mod:`.kernels`: the compiled assembly (linearisation to rows in one numba call, and the flexible
  bounds), tested against the numpy methods of the parts above;
- :mod:`.kernel_records`: the kernels' named argument records and their types in the signatures;
- :mod:`.assembly`: the two assemblers a channel OCP is given, the compiled kernel and the numpy
  reference.
"""
