"""The compiled assembly of the channel QP (:mod:`auv_drake.control.tube.ocp.kernels`) against its numpy
reference (the parts' own methods, ``ChannelOcp(assembler=NumpyAssembler)``): the same QP to 1e-12 relative
in every channel and mode, with and without the stage-0 rows, and the same closed loop."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from auv_drake.bench.stand_in import CHANNEL_BOXES, stand_in_tube
from auv_drake.control.config import ControllersConfig
from auv_drake.control.tube.channel_ocp import ChannelOcp
from auv_drake.control.tube.channel_qp import MODES
from auv_drake.control.tube.ocp import kernels
from auv_drake.control.tube.ocp.assembly import CompiledAssembler, NumpyAssembler
from auv_drake.control.tube.ocp.bounds import FlexibleBounds, NominalBox
from auv_drake.control.tube.ocp.kernel_records import LAYOUT_FINGERPRINT, QpBuffers, record_type
from auv_drake.model.vehicle import load_vehicle

T = 0.05
VEHICLE = load_vehicle()
LIMITS = {"surge": (15.0, 2.0), "heading": (np.deg2rad(20), np.deg2rad(5)), "depth": (np.deg2rad(14), np.deg2rad(5))}
FRACTION = {"surge": 0.3, "heading": 0.1, "depth": 0.2}
RTOL = 1e-12


def _tube(name: str):
    cfg = getattr(ControllersConfig(), name)
    return stand_in_tube(VEHICLE, name, T, *LIMITS[name], fraction=FRACTION[name], Q=cfg.Q, R=cfg.R_increment,
                         rho=0.9, c_w=0.1, c_delta_u=1.0, a=(0.1, 0.05, 0.02))


def _pair(name: str) -> tuple[ChannelOcp, ChannelOcp]:
    """The same channel OCP twice: compiled assembly, numpy reference."""
    cfg, tube = getattr(ControllersConfig(), name), _tube(name)
    return ChannelOcp(name, VEHICLE, tube, cfg, T), ChannelOcp(name, VEHICLE, tube, cfg, T, assembler=NumpyAssembler)


def _step(rng: np.random.Generator, name: str, ocp: ChannelOcp, mode: str, stage0: bool) -> tuple[np.ndarray, dict]:
    """A random, physically valid call: ``(memory, solve arguments)``.

    States in the channel's box (surge also above it in ``startup``/``guarded``, where the bounds
    are relaxed around the measurement), a previous plan near them, stage speeds of the scheduled
    range, small known terms, ``s_0 > 0`` in ``flexible`` mode on most draws.
    """
    n, N = ocp.n, ocp.horizon
    lo, hi = (np.array(b) for b in CHANNEL_BOXES[name])
    if name == "surge":
        x0 = rng.uniform(0.85, 1.3 if mode in ("startup", "guarded") else 1.1, size=1)
        x_d = rng.uniform(0.8, 1.15, size=1)
        u_prev = rng.uniform(-2.0, 5.0)
    else:
        x0 = rng.uniform(lo, hi) * 0.8
        x_d = rng.uniform(lo, hi) * 0.9
        u_prev = rng.uniform(-0.5, 0.5) * LIMITS[name][0]
    plan_x = x0 + rng.normal(0.0, 0.05, (N + 1, n)) * (hi - lo)
    plan_u = u_prev + np.cumsum(rng.normal(0.0, 0.2, N)) * LIMITS[name][1]
    memory, layout = ocp.get_memory(), ocp.memory_layout
    layout.set(memory, "plan_x", plan_x)
    layout.set(memory, "plan_u", plan_u)
    layout.set(memory, "valid", 1.0)
    speeds = rng.uniform(0.9, 1.15, N)
    args = dict(x0=x0, u_prev=u_prev, x_d=x_d, speeds=speeds if rng.uniform() < 0.8 else float(speeds[0]),
                known=rng.normal(0.0, 0.002, n), mode=mode,
                s0=float(rng.uniform(0.05, 1.0)) if mode == "flexible" and rng.uniform() < 0.8 else 0.0,
                shift=bool(rng.uniform() < 0.8))
    if stage0:
        args.update(feedback=float(rng.normal(0.0, 0.05)) * LIMITS[name][0],
                    applied_prev=u_prev + float(rng.normal(0.0, 0.5)) * LIMITS[name][1])
    return memory, args


def _assert_close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """``‖actual − expected‖∞ ≤ 1e-12 ‖expected‖∞`` over the finite entries; infinite entries equal."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    assert actual.shape == expected.shape, what
    finite = np.isfinite(expected)
    assert np.array_equal(actual[~finite], expected[~finite]), what
    scale = float(np.max(np.abs(expected[finite]), initial=0.0))
    error = float(np.max(np.abs(actual[finite] - expected[finite]), initial=0.0))
    assert error <= RTOL * scale, f"{what}: {error:.2e} > {RTOL:.0e} · {scale:.2e}"


@pytest.mark.parametrize("stage0", [False, True], ids=["no-stage0", "stage0"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_kernel_assembles_the_reference_qp(name: str, mode: str, stage0: bool) -> None:
    """Linearisation, condensing, steady state, ``H``, ``b``, every row and the bounds equal the numpy
    parts to 1e-12 (relative, per array) on 25 random calls; the solutions agree to the solver's accuracy."""
    rng = np.random.default_rng([("surge", "heading", "depth").index(name), MODES.index(mode), int(stage0)])
    kernel, reference = _pair(name)
    assert not kernel.reference and reference.reference
    relaxed = 0
    for _ in range(25):
        memory, args = _step(rng, name, kernel, mode, stage0)
        kernel.set_memory(memory)
        reference.set_memory(memory)
        got = kernel.solve(**args)
        qp = [a.copy() for a in (kernel.cost.H, kernel.cost.b, kernel.layout.A, kernel.layout.lo, kernel.layout.hi)]
        want = reference.solve(**args)
        for a, b, what in zip(qp, (reference.cost.H, reference.cost.b, reference.layout.A, reference.layout.lo,
                                   reference.layout.hi), ("H", "b", "A", "lo", "hi")):
            _assert_close(a, b, what)
        for a, b, what in zip(kernel.last_condensed, reference.last_condensed,
                              ("x_free", "G", "x_s", "u_prev", "x_d")):
            _assert_close(a, b, what)
        bounds_args = (args["mode"], args["s0"], args["x0"])
        for a, b, what in zip(kernel.bounds(*bounds_args), reference.bounds(*bounds_args),
                              ("x_lo", "x_hi", "u_max", "du_max", "s")):
            _assert_close(a, b, what)
        relaxed += bool(np.any(kernel.bounds(*bounds_args)[1] > CHANNEL_BOXES[name][1]))
        # the active set solves its equality QP exactly, an interior point only to its tolerance (a
        # warm start at the edge of its KKT test may be accepted on one side only)
        assert got.success == want.success
        _assert_close(got.s, want.s, "s")
        tol = (1e-9 if got.solver == want.solver == "active_set" else 1e-5) * LIMITS[name][0]
        assert np.allclose(got.plan_u, want.plan_u, rtol=0.0, atol=tol)
    if name == "surge" and mode in ("startup", "guarded"):
        assert relaxed > 0, "no draw exercised the relaxed start-up bounds"


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_compiled_flexible_bounds_equal_the_numpy_path(name: str) -> None:
    """:func:`kernels.flexible_bounds` against ``_from_levels(levels(s0))``, with the nominal box, without
    one (eq. 38 as written) and without the ``ē₀`` floor."""
    tube = _tube(name)
    n, N = len(CHANNEL_BOXES[name][0]), getattr(ControllersConfig(), name).horizon
    variants = [dict(box=NominalBox.of(tube, n), rate_floor=0.01, sample_error=0.03),
                dict(box=NominalBox.unbounded(n)), dict(box=None, rate_floor=0.02, sample_error=0.02)]
    for extra in variants:
        compiled = FlexibleBounds(tube.tightening, tube.tube_table, n, N, **extra)
        reference = FlexibleBounds(tube.tightening, tube.tube_table, n, N, compiled=False, **extra)
        for s0 in (1e-3, 0.2, 0.7, 1.5):
            a, b = compiled(s0), reference(s0)
            for x, y, what in zip(a.as_tuple(), b.as_tuple(), ("x_lo", "x_hi", "u_max", "du_max", "s")):
                _assert_close(x, y, what)
            assert a.feasible == b.feasible
        for x, y in zip(compiled(0.0).as_tuple(), reference(0.0).as_tuple()):  # the synthesis' table
            assert np.array_equal(x, y)


def test_one_compiled_signature_takes_any_layout() -> None:
    """Read-only, strided and copied inputs run the one compiled signature: no call compiles."""
    kernel, reference = _pair("heading")
    rng = np.random.default_rng(11)
    memory, args = _step(rng, "heading", kernel, "rigid", True)
    kernel.set_memory(memory)
    first = kernel.solve(**args)
    strided = np.empty((2, 2))
    strided[:, 0] = args["x0"]
    frozen = np.array(args["known"])
    frozen.setflags(write=False)
    kernel.set_memory(memory)
    again = kernel.solve(**{**args, "x0": strided[:, 0], "known": frozen})
    assert again.u0 == first.u0 and np.array_equal(again.plan_x, first.plan_x)
    for kernel in (kernels.assemble, kernels.assemble_flexible, kernels.flexible_bounds):
        assert len(kernel.signatures) == 1, kernel


def test_records_fix_the_kernels_argument_layout() -> None:
    """A record's signature type is given field by field in the record's order; the cached machine code
    was compiled against the records as they are (else the import rebuilt it)."""
    types = dict.fromkeys(QpBuffers._fields, kernels.records.OUT1)
    assert len(record_type(QpBuffers, **types)) == len(QpBuffers._fields)
    with pytest.raises(TypeError, match="QpBuffers"):
        record_type(QpBuffers, **dict(reversed(types.items())))
    assert kernels._compiled_layout() == LAYOUT_FINGERPRINT


@pytest.mark.slow
def test_closed_loop_with_the_kernel_equals_the_reference() -> None:
    """``atmpc`` on ``paper`` for 20 s (guarded start-up until ≈ 15.8 s, then flexible steps from the
    measured ``s_0 > 0``): the kernel and the numpy reference give the same actuation and trajectory
    to rounding, and the same modes."""
    from auv_drake.compare import resolve_synthesis
    from auv_drake.scenario import load_scenario
    from auv_drake.simulation import build_diagram, simulate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenario, synthesis = resolve_synthesis(load_scenario("paper"))
    logs = []
    for reference in (False, True):
        built = build_diagram(scenario, "atmpc", synthesis=synthesis)
        for ocp in built.controller.tube_mpc.controller.ocps.values():
            ocp.set_assembler(NumpyAssembler if reference else CompiledAssembler)
        logs.append(simulate(scenario, "atmpc", 20.0, built=built))
    kernel, numpy_path = logs
    assert np.max(np.abs(kernel.actuation - numpy_path.actuation)) <= 1e-8
    assert np.max(np.abs(kernel.state - numpy_path.state)) <= 1e-8
    assert np.array_equal(kernel.signals["mode"], numpy_path.signals["mode"])
    assert np.count_nonzero(kernel.signals["mode"] == 2) >= 50  # ≥ 50 flexible steps (TubeMode.FLEXIBLE)
