"""The cvxpy reference of the online OCPs (docs/performance.md) solves the same problems as the fast path."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from auv_drake.bench.cvxpy_reference import CvxpyChannelOcp, CvxpyLmpc
from auv_drake.bench.runner import instrument, replay_against_cvxpy
from auv_drake.bench.stand_in import CHANNEL_BOXES, stand_in_tube
from auv_drake.control.config import ControllersConfig
from auv_drake.control.tube.channel_ocp import ChannelOcp
from auv_drake.model.vehicle import load_vehicle

T = 0.05
LIMITS = {"surge": (15.0, 2.0), "heading": (np.deg2rad(20), np.deg2rad(5)), "depth": (np.deg2rad(14), np.deg2rad(5))}
FRACTION = {"surge": 0.3, "heading": 0.1, "depth": 0.2}


@pytest.fixture(scope="module")
def paper():
    from auv_drake.compare import resolve_synthesis
    from auv_drake.scenario import load_scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return resolve_synthesis(load_scenario("paper"))


@pytest.mark.parametrize(("controller", "seconds"), [("mpc", 3.0), ("atmpc", 5.0), ("rtmpc", 11.0)])
@pytest.mark.slow
def test_same_first_inputs_on_a_recorded_closed_loop_sequence(paper, controller, seconds):
    """Record the controller's OCP calls over a closed-loop run (start-up, engagement, tube modes),
    replay each from its recorded memory through our objects and the cvxpy twins: the first inputs
    (LMPC v_d, F_x, δ_r, δ_s) agree to 1e-4 in their SI units."""
    from auv_drake.simulation import build_diagram, simulate

    scenario, synthesis = paper
    built = build_diagram(scenario, controller, synthesis=synthesis)
    rec = instrument(built)
    rec.collect(simulate(scenario, controller, seconds, built=built))
    steps = [s for s in rec.calls if s]
    assert len(steps) >= int(seconds / T) - 1
    result = replay_against_cvxpy(rec, scenario, synthesis, max_steps=45)
    assert result["steps"] >= 40
    for name, diff in result["max_first_input_difference"].items():
        assert diff <= 1e-4, (name, diff)


def _problem(rng, name):
    lo, hi = (np.array(b) for b in CHANNEL_BOXES[name])
    if name == "surge":
        return rng.uniform(0.85, 1.1, 1), rng.uniform(-2.0, 5.0), rng.uniform(0.8, 1.15, 1)
    return rng.uniform(lo, hi) * 0.5, rng.uniform(-0.1, 0.1), rng.uniform(lo, hi) * 0.8


@pytest.mark.parametrize("name", ["surge", "heading", "depth"])
def test_channel_twin_agrees_in_every_mode_with_stage0_rows(name):
    vehicle = load_vehicle()
    cfg = getattr(ControllersConfig(), name)
    tube = stand_in_tube(vehicle, name, T, *LIMITS[name], fraction=FRACTION[name], Q=cfg.Q, R=cfg.R_increment,
                         rho=0.9, c_w=0.1, c_delta_u=1.0, a=(0.1, 0.05, 0.02))
    ocp = ChannelOcp(name, vehicle, tube, cfg, T)
    twin = CvxpyChannelOcp(ChannelOcp(name, vehicle, tube, cfg, T))
    rng = np.random.default_rng(8)
    compared = 0
    for mode in ("startup", "rigid", "flexible"):
        for _ in range(8):
            x0, u_prev, x_d = _problem(rng, name)
            speed = rng.uniform(0.9, 1.15)
            s0 = float(rng.uniform(0.0, 0.5))
            fb = float(rng.uniform(-0.1, 0.1)) * LIMITS[name][1]
            ocp.reset(x0, u_prev)
            twin.ocp.reset(x0, u_prev)
            a = ocp.solve(x0, u_prev, x_d, speed, None, mode, s0, feedback=fb, applied_prev=u_prev + fb)
            u0, ok = twin.solve(x0, u_prev, x_d, speed, None, mode, s0, feedback=fb, applied_prev=u_prev + fb)
            assert a.success == ok
            if ok:
                compared += 1
                assert abs(a.u0 - u0) <= 1e-4 * max(1.0, LIMITS[name][0]), (mode, a.u0, u0)
    assert compared >= 12


def test_lmpc_twin_is_dpp_and_rejects_other_jacobians():
    from auv_drake.control.config import GuidanceConfig
    from auv_drake.control.guidance.lmpc import LmpcGuidance

    twin = CvxpyLmpc(LmpcGuidance(GuidanceConfig(), T))
    assert twin.problem.is_dpp()
    with pytest.raises(ValueError):
        CvxpyLmpc(LmpcGuidance(dataclasses.replace(GuidanceConfig(), jacobian="linearised"), T))


def test_bench_report_has_the_documented_keys(tmp_path):
    """``auv-drake bench`` plumbing on a short run (no timing asserted): JSON keys and the table."""
    import argparse
    import json

    from auv_drake.bench import add_bench_parser

    parser = argparse.ArgumentParser()
    add_bench_parser(parser.add_subparsers(dest="command"))
    out = tmp_path / "bench.json"
    args = parser.parse_args(["bench", "--steps", "40", "--cvxpy-steps", "5", "--no-scaling",
                              "--controllers", "mpc,atmpc", "--out", str(out)])
    assert args.handler(args) == 0
    report = json.loads(out.read_text())
    for name in ("mpc", "atmpc"):
        r = report["controllers"][name]
        assert set(r["step_time_ms"]) >= {"median", "p99", "max"}
        assert r["realtime_factor"] > 0
        assert {"lmpc", "trigger", "surge", "heading", "depth", "drake_framework_mean"} <= set(r["breakdown_ms"])
        assert set(r["breakdown_ms"]["heading"]) == {"update", "solve", "total"}
        assert report["cvxpy_ratio"][name] > 0
    assert {"cpu", "cores", "python", "drake"} <= set(report["machine"])
    with pytest.raises(SystemExit):
        parser.parse_args(["bench", "--steps", "0"])
