"""Per-step solve times of the online QPs, OSQP against Clarabel (measured to choose the order of the solver chain).

``python -m auv_drake.bench.timing`` runs each channel OCP (every mode) and the LMPC along a
short closed-loop-like sequence (the nominal model driven by its own solution towards changing
set points) with each solver as the only solver, and prints median / p90 / max wall times and the
failure counts. Used for ``docs/decisions-control.md``; not part of the control loop.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from auv_drake.bench.stand_in import stand_in_tube
from auv_drake.control.config import ControllersConfig, GuidanceConfig, SolverConfig
from auv_drake.control.guidance.lmpc import LmpcGuidance
from auv_drake.control.tube.channel_ocp import ChannelOcp
from auv_drake.model.reference import PaperSinePath
from auv_drake.model.vehicle import load_vehicle

__all__ = ["measure_channel_solvers", "measure_lmpc_solvers"]

_LIMITS = {"surge": (15.0, 2.0), "heading": (np.deg2rad(20), np.deg2rad(5)), "depth": (np.deg2rad(14), np.deg2rad(5))}
_TARGETS = {"surge": [(1.0,), (1.1,), (0.95,)], "heading": [(-0.02, 0.05), (0.02, -0.05), (0.0, 0.0)],
            "depth": [(0.0, 0.02), (0.005, -0.02), (0.0, 0.0)]}


def measure_channel_solvers(steps: int = 150, tubes: dict | None = None, period: float = 0.05) -> dict:
    """Wall times (s) of ``ChannelOcp.solve`` per channel, mode and solver (only that solver)."""
    vehicle = load_vehicle()
    cc = ControllersConfig()
    out: dict = {}
    for name in ("surge", "heading", "depth"):
        cfg = getattr(cc, name)
        tube = (tubes or {}).get(name) or stand_in_tube(vehicle, name, period, *_LIMITS[name], fraction=0.1,
                                                        Q=cfg.Q, R=cfg.R_increment)
        for solver in ("clarabel", "osqp"):
            ocp = ChannelOcp(name, vehicle, tube, dataclasses.replace(
                cfg, solver=SolverConfig(primary=solver, fallback="none")), period)
            for mode in ("startup", "rigid", "flexible"):
                x = np.array([1.0]) if name == "surge" else np.zeros(2)
                u = 0.0
                ocp.reset(x, u)
                ocp.stats.reset()
                ocp.stats.timing = True  # the solve and total samples read below
                fails = 0
                for k in range(steps):
                    target = np.array(_TARGETS[name][(k // 50) % 3])
                    sol = ocp.solve(x, u, target, 1.0, None, mode)
                    fails += not sol.success
                    x, u = sol.plan_x[1], sol.u0
                solve, total = ocp.stats.samples[f"{name}.solve"], ocp.stats.samples[f"{name}.total"]
                out[(name, mode, solver)] = {
                    "solve_median_s": float(np.median(solve)), "solve_p90_s": float(np.percentile(solve, 90)),
                    "solve_max_s": float(np.max(solve)), "total_median_s": float(np.median(total)),
                    "failures": fails}
    return out


def measure_lmpc_solvers(steps: int = 150, period: float = 0.05) -> dict:
    """Wall times (s) of one LMPC step per solver along the paper path (pose from the plan)."""
    path = PaperSinePath(PaperSinePath.Parameters())
    out = {}
    for solver in ("clarabel", "osqp"):
        lmpc = LmpcGuidance(dataclasses.replace(GuidanceConfig(), solver=solver), period,
                            lambda t: (lambda p: (p.pose, p.velocity))(path.evaluate(t)),
                            initial_speed=np.array([0.5, 0, 0, 0, 0]))
        pose = path.evaluate(0.0).pose + np.array([-0.5, 0.3, 0.0, 0.0, 0.2])
        times = []
        for k in range(steps):
            t0 = time.perf_counter()
            lmpc.step(k * period, pose)
            times.append(time.perf_counter() - t0)
            pose = lmpc.last_result.predicted_poses[1]
        out[solver] = {"step_median_s": float(np.median(times)), "step_max_s": float(np.max(times)),
                       "failures": lmpc.qp_failures}
    return out


def main() -> None:  # pragma: no cover - manual benchmark
    for key, value in measure_channel_solvers().items():
        print(key, {k: (f"{v * 1e6:.0f} us" if k.endswith("_s") else v) for k, v in value.items()})
    for key, value in measure_lmpc_solvers().items():
        print("lmpc", key, {k: (f"{v * 1e6:.0f} us" if k.endswith("_s") else v) for k, v in value.items()})


if __name__ == "__main__":  # pragma: no cover
    main()
