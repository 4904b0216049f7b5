"""The shared solver chain (``auv_drake.control.solvers``), its owners' fallbacks and opt-in timing.

- the chain: a first-solver success is the solver's own point (bit for bit), a failed primary falls
  back to the next solver and is counted, all failed is ``None`` and counted as a fallback;
- the path guidance: the compiled update equals the numpy reference along a run that starts far
  behind and off the path (catch-up, approach, acquisition); with Clarabel failing it is solved by
  OSQP; its update and solve are timed only when its statistics ask for it;
- timing on or off gives the same numbers (the LMPC, a closed loop), and the ILOS step times are
  per run.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, MathematicalProgram, MathematicalProgramResult, SolverOptions

from auv_drake.control.guidance.lmpc import LmpcGuidance
from auv_drake.control.guidance.path_guidance import UnderactuatedGuidance
from auv_drake.control.solvers import SolverChain, solver_order
from auv_drake.control.statistics import Statistics
from auv_drake.control.tube.ocp.solvers import ChannelSolverChain
from auv_drake.control.tube.ocp.solvers import SolverChain as ChannelChainName
from auv_drake.model.dynamics import STATE_SIZE
from auv_drake.model.reference import PaperSinePath
from auv_drake.model.vehicle import load_vehicle
from auv_drake.scenario import load_scenario
from auv_drake.simulation import build_diagram, simulate


class _FailingSolver:
    """A Drake solver stand-in whose next ``budget`` calls return an unsolved result."""

    def __init__(self, solver, budget: int) -> None:
        self._solver, self.budget, self.calls = solver, budget, 0

    def Solve(self, *args, **kwargs):  # noqa: N802 - Drake's name
        self.calls += 1
        if self.budget > 0:
            self.budget -= 1
            return MathematicalProgramResult()
        return self._solver.Solve(*args, **kwargs)


def _box_qp(active_set: bool = False):
    """``min ½‖z − (2, −3)‖², −1 ≤ z ≤ 1, z_0 + z_1 ≤ 0.5`` as a program built once and its chain."""
    prog = MathematicalProgram()
    z = prog.NewContinuousVariables(2, "z")
    cost = prog.AddQuadraticCost(np.eye(2), np.zeros(2), z, is_convex=True)
    rows = prog.AddLinearConstraint(np.array([[1.0, 1.0]]), [-np.inf], [0.5], z)
    box = prog.AddBoundingBoxConstraint(-np.ones(2), np.ones(2), z)
    H, b = np.eye(2), -np.array([2.0, -3.0])
    A = np.vstack([np.eye(2), [[1.0, 1.0]]])
    lo, hi = np.array([-1.0, -1.0, -1e9]), np.array([1.0, 1.0, 0.5])
    scale = np.ones(3)
    chain = SolverChain(prog, cost, z, 3, solver_order("clarabel"), active_set=active_set,
                        osqp_options={"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": 1, "verbose": 0})

    def write():
        cost.evaluator().UpdateCoefficients(H, b)
        rows.evaluator().UpdateCoefficients(A[2:], lo[2:], hi[2:])
        box.evaluator().set_bounds(lo[:2], hi[:2])

    return chain, prog, (H, b, A, lo, hi, scale, write)


def test_solver_order():
    assert solver_order("clarabel") == ("clarabel", "osqp")
    assert solver_order("osqp") == ("osqp", "clarabel")
    assert solver_order("clarabel", "none") == ("clarabel",)
    assert solver_order("osqp", "osqp") == ("osqp",)
    with pytest.raises(ValueError):
        solver_order("mosek")


def test_a_first_solver_success_is_that_solvers_point():
    chain, prog, qp = _box_qp()
    solution = chain.solve(*qp)
    direct = ClarabelSolver().Solve(prog, None, SolverOptions()).get_x_val()
    assert solution.solver == "clarabel" and not solution.secondary
    np.testing.assert_array_equal(solution.z, direct)
    np.testing.assert_allclose(solution.z, [1.0, -1.0], atol=1e-7)
    assert chain.counts == {"solves": 1, "warm_hits": 0, "qp_failures": 0, "secondary_solves": 0, "fallbacks": 0}


def test_a_failed_primary_falls_back_and_is_counted():
    chain, _, qp = _box_qp()
    chain._clarabel = _FailingSolver(chain._clarabel, budget=1)
    solution = chain.solve(*qp)
    assert solution.solver == "osqp" and solution.secondary
    np.testing.assert_allclose(solution.z, [1.0, -1.0], atol=1e-6)
    chain._clarabel.budget = 1
    chain._osqp = _FailingSolver(chain._osqp, budget=1)
    assert chain.solve(*qp) == (None, "none", True)
    assert chain.counts["qp_failures"] == 2 and chain.counts["secondary_solves"] == 1
    assert chain.fallbacks == 1 and chain.qp_failures == 2


def test_a_warm_start_hit_skips_the_program():
    chain, _, qp = _box_qp(active_set=True)
    first = chain.solve(*qp)
    writes = []
    second = chain.solve(*qp[:-1], lambda: writes.append(1))
    assert second.solver == "active_set" and not writes
    np.testing.assert_allclose(second.z, first.z, atol=1e-7)
    assert chain.counts["warm_hits"] == 1 + (first.solver == "active_set")


def test_the_channel_chain_keeps_its_interface():
    assert ChannelChainName is ChannelSolverChain and issubclass(ChannelSolverChain, SolverChain)


def test_solve_times_are_kept_only_when_timing():
    chain, _, qp = _box_qp()
    chain.solve(*qp)
    assert not chain.stats.samples
    chain.stats = Statistics(timing=True)
    chain.solve(*qp)
    assert len(chain.stats.samples["qp.solve"]) == 1


# ---------------------------------------------------------------------------- path guidance
def _helix_guidance(reference: bool = False, **kwargs) -> UnderactuatedGuidance:
    scenario = load_scenario("helix")
    return UnderactuatedGuidance(scenario.guidance, load_vehicle(scenario.vehicle.data),
                                 scenario.simulation.control_period_s, initial_speed=np.array([0.5, 0, 0, 0, 0]),
                                 yaw_rate_max=0.06, rudder_max=0.26, surge_min=0.9, approach_yaw_rate_max=0.1,
                                 surge_max=1.1, reference=reference, **kwargs)


def _line_preview(t: float, n: int, speed: float = 1.0) -> np.ndarray:
    """The reference along a climbing, turning line at ``t + 0.5 k`` (η_r, u_sr)."""
    times = t + 0.5 * np.arange(n + 1)
    preview = np.zeros((n + 1, 6))
    preview[:, 0] = speed * times
    preview[:, 1] = 0.02 * times**2
    preview[:, 2] = -0.03 * times
    preview[:, 3] = 0.03
    preview[:, 4] = np.arctan2(0.04 * times, speed)
    preview[:, 5] = speed
    return preview


def test_the_compiled_update_equals_the_numpy_reference():
    """Released 12 m behind and 6 m beside a curved climbing path, the guidance runs through
    catch-up, approach and acquisition; the compiled and the numpy update give the same commands and
    memories to rounding on every step (from the same memory, driven by a crude kinematic plant)."""
    fast, reference = _helix_guidance(), _helix_guidance(reference=True)
    state = np.zeros(STATE_SIZE)
    state[0], state[1], state[5] = -12.0, 6.0, 0.5
    current = np.array([0.05, -0.03, 0.0])
    period = fast.period
    caught_up = acquired = False
    for k in range(400):
        t = k * period
        preview = _line_preview(t, fast.horizon)
        memory = fast.get_memory()
        reference.set_memory(memory)
        v_fast = fast.step(state, preview, current)
        v_reference = reference.step(state, preview, current)
        np.testing.assert_allclose(v_fast, v_reference, rtol=0, atol=1e-10)
        np.testing.assert_allclose(fast.get_memory(), reference.get_memory(), rtol=0, atol=1e-9)
        caught_up |= fast.catch_up_lag_s > 0.0
        acquired |= fast.path_acquired
        # the crude plant: the commanded rates and surge, the pose integrated with the kinematics
        theta, psi = state[3], state[4]
        state[5:] = 0.8 * state[5:] + 0.2 * v_fast
        u, v, w, q, r = state[5:]
        state[0] += period * (np.cos(psi) * np.cos(theta) * u - np.sin(psi) * v)
        state[1] += period * (np.sin(psi) * np.cos(theta) * u + np.cos(psi) * v)
        state[2] += period * (-np.sin(theta) * u + w)
        state[3] += period * q
        state[4] += period * r
    assert caught_up and acquired
    assert fast.qp_failures == 0 and fast.fallbacks == 0


def test_the_path_guidance_falls_back_to_osqp():
    """With Clarabel failing and the warm start missing, OSQP solves the guidance QP: counted as a
    QP failure, not a fallback, and the command is Clarabel's to the solvers' tolerance."""
    scenario_state = np.zeros(STATE_SIZE)
    scenario_state[0], scenario_state[1], scenario_state[5] = -1.0, 1.5, 1.0
    commands = []
    for fail in (False, True):
        guidance = _helix_guidance()
        chain = guidance.chain
        chain.warm.solve = lambda *args, **kwargs: None  # always a miss: the Drake solvers run
        if fail:
            chain._clarabel = _FailingSolver(chain._clarabel, budget=10**6)
        commands.append(guidance.step(scenario_state, _line_preview(0.0, guidance.horizon)))
        assert guidance.fallbacks == 0
        assert guidance.qp_failures == (1 if fail else 0)
    np.testing.assert_allclose(commands[1], commands[0], atol=1e-5)


def test_the_path_guidance_holds_its_command_when_every_solver_fails():
    guidance = _helix_guidance()
    chain = guidance.chain
    chain.warm.solve = lambda *args, **kwargs: None
    chain._clarabel = _FailingSolver(chain._clarabel, budget=1)
    chain._osqp = _FailingSolver(chain._osqp, budget=1)
    state = np.zeros(STATE_SIZE)
    state[5] = 0.5
    v_d = guidance.step(state, _line_preview(0.0, guidance.horizon))
    assert guidance.fallbacks == 1 and guidance.qp_failures == 1
    assert v_d[0] == pytest.approx(0.5)  # the previous surge command, held


def test_guidance_timing_is_opt_in_and_changes_nothing():
    untimed, timed = _helix_guidance(), _helix_guidance(stats=Statistics(timing=True))
    state = np.zeros(STATE_SIZE)
    state[0], state[5] = -1.0, 1.0
    for k in range(5):
        preview = _line_preview(0.05 * k, untimed.horizon)
        np.testing.assert_array_equal(untimed.step(state, preview), timed.step(state, preview))
    np.testing.assert_array_equal(untimed.get_memory(), timed.get_memory())
    assert not untimed.stats.samples
    assert len(timed.stats.samples["guidance.update"]) == 5 and len(timed.stats.samples["guidance.solve"]) == 5


def test_lmpc_timing_is_opt_in_and_changes_nothing():
    path = PaperSinePath(PaperSinePath.Parameters())
    scenario = load_scenario("paper")

    def reference(t):
        point = path.evaluate(t)
        return point.pose, point.velocity

    runs = []
    for stats in (None, Statistics(timing=True)):
        lmpc = LmpcGuidance(scenario.guidance, 0.05, reference, initial_speed=np.array([0.5, 0, 0, 0, 0]), stats=stats)
        pose = path.evaluate(0.0).pose + np.array([-0.5, 0.3, 0.0, 0.0, 0.2])
        commands = []
        for k in range(20):
            commands.append(lmpc.step(k * 0.05, pose))
            pose = lmpc.last_result.predicted_poses[1]
        runs.append((np.array(commands), lmpc))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1].last_result.solve_time_s == 0.0 and not runs[0][1].stats.samples
    assert len(runs[1][1].stats.samples["guidance.update"]) == 20
    assert runs[0][1].qp_failures == 0 and runs[0][1].fallbacks == 0


def test_a_closed_loop_without_timing_gives_the_same_log():
    scenario = load_scenario("helix")
    logs = [simulate(scenario, "mpc", 3.0, built=build_diagram(scenario, "mpc", timing=timing))
            for timing in (True, False)]
    for name in ("state", "actuation"):
        np.testing.assert_array_equal(getattr(logs[0], name), getattr(logs[1], name))
    assert logs[0].controller_stats["step_time_ms"]["median"] is not None
    assert logs[1].controller_stats["step_time_ms"]["median"] is None


def test_ilos_step_times_are_per_run_and_opt_in():
    scenario = load_scenario("helix")
    built = build_diagram(scenario, "ilos-pid")
    steps = int(round(2.0 / scenario.simulation.control_period_s))
    for _ in range(2):  # the same diagram twice: the second run reports its own steps only
        simulate(scenario, "ilos-pid", 2.0, built=built)
        assert steps <= len(built.controller.step_times) <= steps + 1
    untimed = build_diagram(scenario, "ilos-pid", timing=False)
    log = simulate(scenario, "ilos-pid", 1.0, built=untimed)
    assert untimed.controller.step_times == [] and log.controller_stats["step_time_ms"]["median"] is None
