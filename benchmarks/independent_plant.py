"""Controllers designed on Prestero's model, run on an independent plant: the table of ``docs/results.md``,
"Measurements behind the design", §13.2.

Every controller (``mpc``, ``rtmpc``, ``atmpc``, ``ilos-pid``) keeps its design on
``vehicle.data = remus100`` (Prestero 2001, ``δ̄`` from the scenario) and runs on the REMUS 100 of
Fossen's MSS Python Vehicle Simulator (``plant: {data: remus100_mss, delta_cd: 0}``,
``docs/design.md`` §2.1) across the scenarios of the default suite, for 100 s each. The table gives
the steady-phase (t ≥ 30 s) maximum position deviation from the timed reference, the path figures of
``metrics.json`` (``path_following``: the acquisition time, the largest cross-track error after the
path was first reached, the along-track lag at the end, whether the path was lost: :func:`row`), the
state-box violations after box entry, the tube-mode violations, the lowest run-time certificate
precondition and the model precondition, when the tube was handed back to the start-up OCP
(``tube_hand_back``, ``docs/design.md`` §9) and the fallbacks. ``--pair`` adds the run pair of a ``δ̄ = 0.2``
design against a ``δ_CD = 0.2`` and a ``δ_CD = 0.3`` plant (Prestero's model) on ``paper``; ``--radii``
the ``helix`` scenario on the MSS plant at other radii (the envelope of paths it can follow)::

    python benchmarks/independent_plant.py --json results/independent_plant.json          # suite on MSS
    python benchmarks/independent_plant.py --pair --json results/independent_plant.json   # and the pair
    python benchmarks/independent_plant.py --radii 30,40,60 --json results/independent_plant.json  # wider helices
    python benchmarks/independent_plant.py --table results/independent_plant.json        # print a stored table
    python benchmarks/independent_plant.py --feasibility   # the paths' radii against the turning circles
    python benchmarks/independent_plant.py --distance      # the MSS plant against the design's model set
    python benchmarks/independent_plant.py --figure docs/independent/hand-back.png   # cross-track, the hand-back

With ``--json`` every finished run is written at once and runs already in the file are not repeated.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from auv_drake.config import ConfigError
from auv_drake.metrics import compute_metrics
from auv_drake.scenario import load_scenario, make_path_shape, scenario_directory
from auv_drake.simulation import simulate
from auv_drake.synthesis.synthesize import synthesize

CONTROLLERS = ("mpc", "rtmpc", "atmpc", "ilos-pid")
DURATION_S = 100.0
MSS_PLANT = {"data": "remus100_mss", "delta_cd": 0.0}


def suite_scenarios() -> list[str]:
    """The scenarios of ``auv_drake/scenarios/suites/default.yaml``."""
    data = yaml.safe_load((scenario_directory() / "suites" / "default.yaml").read_text())
    return list(data["scenarios"])


def helix_of_radius(radius_m: float) -> dict[str, Any]:
    """The ``reference`` section of the ``helix`` scenario with its radius set to ``radius_m``, flown
    at the same 1 m/s (angular rate ``1 / radius``) and descent."""
    reference = yaml.safe_load((scenario_directory() / "helix.yaml").read_text())["reference"]
    speed = reference["parameters"]["radius_m"] * reference["parameters"]["angular_rate_rad_s"]
    reference["parameters"].update(center_m=[0.0, radius_m, 0.0], radius_m=radius_m,
                                   angular_rate_rad_s=speed / radius_m)
    return reference


def cases(pair: bool, radii: list[float] | None = None) -> list[tuple[str, str, dict[str, Any]]]:
    """``(label, scenario, overrides)``: the suite on the MSS plant, optionally the ``δ̄`` pair, and
    optionally the ``helix`` scenario on the MSS plant at other radii (each design re-derived from
    its mission, ``docs/design.md`` §14)."""
    out = [(f"{name} on MSS", name, {"plant": MSS_PLANT}) for name in suite_scenarios()]
    for radius in radii or []:
        out.append((f"helix of radius {radius:g} m on MSS", "helix",
                    {"plant": MSS_PLANT, "reference": helix_of_radius(radius)}))
    if pair:
        for delta in (0.2, 0.3):
            out.append((f"paper, design 0.2, plant delta_CD {delta}", "paper",
                        {"vehicle": {"design_uncertainty": 0.2}, "plant": {"delta_cd": delta}}))
    return out


def _lowest(values: list[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return min(present) if present else None


def row(metrics: dict[str, Any]) -> dict[str, Any]:
    """The table's figures of one run's ``metrics.json``.

    The path figures are the ``path_following`` block's (``docs/metrics.md``): the acquisition time
    (from which the cross-track error stays within ``simulation.acquisition_threshold_m``, 0.1 m, to
    the end), the largest cross-track error after the path was first reached, the along-track lag at
    the end and whether the path was lost (cross-track beyond ``simulation.lost_path_cross_track_m``,
    1 m, after it was first reached; a run that diverged or never reached the path counts as lost).
    """
    path = metrics["path_following"]
    cross = path["cross_track_max_after_acquisition_m"]
    out: dict[str, Any] = {
        "steady_max_m": metrics["steady_phase"]["max_position_deviation_m"],
        "acquisition_s": path["acquisition_time_s"],
        "cross_track_m": cross,
        "along_track_lag_m": path["along_track_lag_final_m"],
        "lost": bool(metrics["diverged"] or cross is None or path["lost_path"]),
        "after_box_entry": (metrics.get("constraint_violations_after_box_entry") or {}).get("state"),
        "fallbacks": metrics.get("fallbacks"),
        "beyond_design": metrics["plant"]["beyond_design"],
        "hand_back": metrics.get("tube_hand_back"),
    }
    cert = metrics.get("certificate")
    if cert:
        pre = cert["preconditions"]
        out["tube_violations"] = sum((metrics.get("constraint_violations") or {}).values())
        out["containment"] = _lowest(list((metrics.get("tube_containment") or {}).values()))
        out["preconditions"] = _lowest([pre["speed_range"], pre["current_error"], *pre["nominal_box"].values(),
                                        *pre["nominal_input"].values()])
        out["model_precondition"] = pre["model"]
    return out


def run_case(scenario_name: str, overrides: dict[str, Any], controller: str) -> dict[str, Any]:
    """One controller on one case (100 s); its row."""
    scenario = load_scenario(scenario_name, {**overrides, "simulation": {"duration_s": DURATION_S}})
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        synthesis = None if controller == "ilos-pid" else synthesize(scenario)
        log = simulate(scenario, controller, synthesis=synthesis) if synthesis else simulate(scenario, controller)
    metrics = compute_metrics(log, scenario, synthesis)
    return {**row(metrics), "wall_s": time.perf_counter() - start}


def model_distance(scenario_name: str = "paper", points: int = 5) -> dict[str, list[float]]:
    """How far the MSS plant lies from the design's model set, in the design's force units.

    Over a grid of the synthesis state box ``ν`` (:func:`auv_drake.synthesis.mismatch.full_state_box`,
    ``points`` per axis), the actuator limits (``F_x ∈ {0, max}``, fins ``{−max, 0, max}``) and level
    pitch: ``distance`` is, per row ``(X, Y, Z, M, N)``, the largest ``|M_P M_MSS⁻¹ F_MSS − F_P|`` —
    the force the design model would need to explain the MSS plant's acceleration — and ``covered``
    the largest ``δ̄ |h_P|``, the part of the design's mismatch bound the parametric uncertainty gives.
    """
    import itertools

    from auv_drake.model.dynamics import control_forces, hydrodynamic_forces, restoring_forces
    from auv_drake.model.vehicle import load_vehicle
    from auv_drake.scenario import design_uncertainty
    from auv_drake.synthesis.mismatch import full_state_box

    scenario = load_scenario(scenario_name)
    design, plant = load_vehicle(scenario.vehicle.data), load_vehicle("remus100_mss")
    shaping = design.mass_matrix() @ np.linalg.inv(plant.mass_matrix())
    lower, upper = full_state_box(scenario)
    limits = scenario.actuators.magnitude()
    radius = design_uncertainty(scenario)
    distance, covered = np.zeros(5), np.zeros(5)
    axes = [np.linspace(lo, hi, points) for lo, hi in zip(lower, upper)]
    inputs = list(itertools.product((0.0, limits[0]), (-limits[1], 0.0, limits[1]), (-limits[2], 0.0, limits[2])))
    for nu in itertools.product(*axes):
        velocity = np.array(nu)
        h_design = hydrodynamic_forces(design, velocity)
        covered = np.maximum(covered, radius * np.abs(h_design))
        for tau in inputs:
            actuation = np.array(tau)
            f_design = h_design + restoring_forces(design, 0.0) + control_forces(design, velocity[0], actuation)
            f_plant = (hydrodynamic_forces(plant, velocity) + restoring_forces(plant, 0.0)
                       + control_forces(plant, velocity[0], actuation))
            distance = np.maximum(distance, np.abs(shaping @ f_plant - f_design))
    return {"rows": ["X", "Y", "Z", "M", "N"], "distance": distance.tolist(), "covered": covered.tolist()}


def steady_turn_radius(data: str, rudder_rad: float, speed: float = 1.0, duration_s: float = 250.0) -> float:
    """Open-loop steady turning radius ``U / |r|`` (m) of a vehicle data file at a constant rudder,
    the surge speed held at ``speed`` by a stiff proportional thrust."""
    from scipy.integrate import solve_ivp

    from auv_drake.model.dynamics import state_derivative
    from auv_drake.model.vehicle import load_vehicle

    vehicle = load_vehicle(data)
    surge_mass = vehicle.mass_matrix()[0, 0]

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return state_derivative(vehicle, x, np.array([20.0 * surge_mass * (speed - x[5]), rudder_rad, 0.0]))

    x0 = np.zeros(10)
    x0[5] = speed
    x = solve_ivp(rhs, (0.0, duration_s), x0, max_step=0.5, rtol=1e-7, atol=1e-9).y[:, -1]
    return float(np.hypot(x[5], x[6]) / abs(x[9]))


def path_radius(scenario_name: str) -> float:
    """The tightest horizontal radius of curvature of the scenario's path over its 100 s (m)."""
    scenario = load_scenario(scenario_name)
    shape = make_path_shape(scenario.reference)
    times = np.arange(0.0, DURATION_S, 0.05)
    velocity, acceleration = shape.velocity(times), shape.acceleration(times)
    curvature = np.abs(velocity[0] * acceleration[1] - velocity[1] * acceleration[0]) / np.maximum(
        np.hypot(velocity[0], velocity[1]) ** 3, 1e-12)
    return float(1.0 / curvature.max()) if curvature.max() > 0.0 else math.inf


def feasibility_table() -> str:
    """Per suite scenario: the path's tightest radius against the smallest steady circle of each model
    at the scenario's rudder limit (1 m/s; the radius hardly depends on the speed)."""
    lines = ["| scenario | path's tightest radius (m) | MSS circle at the rudder limit (m) | Prestero's (m) |",
             "|---|---|---|---|"]
    for name in suite_scenarios():
        rudder = float(load_scenario(name).actuators.magnitude()[1])
        lines.append(f"| {name} | {path_radius(name):.1f} | {steady_turn_radius('remus100_mss', rudder):.1f} | "
                     f"{steady_turn_radius('remus100', rudder):.1f} |")
    return "\n".join(lines)


def hand_back_figure(path: Path, scenarios: tuple[str, ...] = ("line-cross-current", "lawnmower")) -> None:
    """Cross-track error against time on the MSS plant, per scenario: ``rtmpc`` with the hand-back
    (the default), ``rtmpc`` with the tube kept (``hand_back_after_breach_s: None``) and ``mpc``, the
    hand-back time marked (``docs/results.md`` §13.2)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from auv_drake.analysis.path_projection import project_onto_path
    from auv_drake.viz.common import controller_color

    runs = (("rtmpc", "rtmpc, handed back (default)", {}, "-"),
            ("rtmpc", "rtmpc, tube kept", {"hand_back_after_breach_s": None}, "--"),
            ("mpc", "mpc", {}, "-"))
    figure = Figure(figsize=(10.0, 3.6 * len(scenarios)), layout="constrained")
    FigureCanvasAgg(figure)
    for row, name in enumerate(scenarios):
        axes = figure.add_subplot(len(scenarios), 1, row + 1)
        for index, (controller, label, controllers, style) in enumerate(runs):
            scenario = load_scenario(name, {"plant": MSS_PLANT, "controllers": controllers,
                                            "simulation": {"duration_s": DURATION_S}})
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                synthesis = synthesize(scenario)
                log = simulate(scenario, controller, synthesis=synthesis)
            metrics = compute_metrics(log, scenario, synthesis)
            cross = project_onto_path(make_path_shape(scenario.reference), log.time, log.pose[:, :3]).cross_track_m
            color = controller_color(controller, index)
            axes.plot(log.time, cross, style, color=color, label=label, linewidth=1.4)
            event = metrics.get("tube_hand_back")
            if event:
                axes.axvline(event["time_s"], color=color, linewidth=0.8, linestyle=":")
                axes.text(event["time_s"] + 0.8, 0.5, f"hand-back at {event['time_s']:.1f} s ({event['channel']})",
                          transform=axes.get_xaxis_transform(), fontsize=8, color=color, rotation=90, va="center")
        axes.axhline(scenario.simulation.lost_path_cross_track_m, color="0.5", linewidth=0.8, linestyle="--")
        axes.set_yscale("symlog", linthresh=0.1)
        axes.set_ylim(bottom=0.0)
        axes.set_ylabel("cross-track (m; linear below 0.1)")
        axes.set_title(f"{name} on MSS's REMUS 100 (designs on Prestero's model)", fontsize=10)
        axes.grid(True, which="both", alpha=0.3)
        axes.legend(loc="upper right", fontsize=8)
    axes.set_xlabel("time (s)")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _hand_back(r: dict[str, Any]) -> str:
    """``time s (channel)`` of the tube's hand-back to the start-up OCP, ``no``, or ``–`` for a run
    without tube steps (``mpc``, ``ilos-pid``, a tube that never engaged)."""
    if r.get("containment") is None:
        return "–"
    event = r.get("hand_back")
    return f"{event['time_s']:.1f} s ({event['channel']})" if event else "no"


def table(results: dict[str, dict[str, dict[str, Any]]]) -> str:
    """Markdown table: one line per case and controller."""
    lines = [
        "| case | controller | steady max (m) | acquired at (s) | cross-track (m) | along-track lag (m) | lost "
        "| after box entry | tube violations | containment (lowest) | preconditions (lowest) | model precondition "
        "| handed back | fallbacks |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, runs in results.items():
        for controller in CONTROLLERS:
            r = runs.get(controller)
            if r is None:
                continue
            if "error" in r:
                lines.append(f"| {label} | {controller} | error: {r['error']} |" + " |" * 11)
                continue
            lines.append(
                f"| {label} | {controller} | {_fmt(r['steady_max_m'])} | {_fmt(r.get('acquisition_s'), 1)} | "
                f"{_fmt(r['cross_track_m'])} | "
                f"{_fmt(r.get('along_track_lag_m'), 2)} | "
                f"{_fmt(r['lost'])} | {_fmt(r['after_box_entry'])} | {_fmt(r.get('tube_violations'))} | "
                f"{_fmt(r.get('containment'))} | {_fmt(r.get('preconditions'))} | "
                f"{_fmt(r.get('model_precondition'))} | {_hand_back(r)} | {_fmt(r['fallbacks'])} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pair", action="store_true", help="also the delta-bar 0.2 design against 0.2 / 0.3 plants")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS), help="comma-separated (default: all four)")
    parser.add_argument("--json", type=Path, default=None, help="write (and resume from) the figures as JSON")
    parser.add_argument("--table", type=Path, default=None, help="print the table of a stored JSON and exit")
    parser.add_argument("--distance", action="store_true", help="print how far the MSS plant is from the design")
    parser.add_argument("--figure", type=Path, default=None,
                        help="draw the hand-back figure (cross-track on the MSS plant) to this PNG and exit")
    parser.add_argument("--radii", default="",
                        help="also the helix at these radii on the MSS plant (comma-separated, m)")
    parser.add_argument("--feasibility", action="store_true", help="print the paths' radii against the turning circles")
    args = parser.parse_args(argv)
    if args.feasibility:
        print(feasibility_table())
        return 0
    if args.figure is not None:
        hand_back_figure(args.figure)
        print(f"wrote {args.figure}")
        return 0
    if args.distance:
        figures = model_distance()
        print("| row | " + " | ".join(figures["rows"]) + " |\n|---|" + "---|" * 5)
        print("| MSS − design (force units) | " + " | ".join(f"{v:.3g}" for v in figures["distance"]) + " |")
        print("| δ̄ max abs(h) of the design | " + " | ".join(f"{v:.3g}" for v in figures["covered"]) + " |")
        return 0
    if args.table is not None:
        try:
            print(table(json.loads(args.table.read_text())))
        except (OSError, ValueError) as error:
            print(f"error: --table: cannot read {args.table}: {error}", file=sys.stderr)
            return 2
        return 0
    try:
        radii = [float(value) for value in args.radii.split(",") if value.strip()]
    except ValueError:
        print(f"error: --radii: comma-separated radii in metres, got {args.radii!r}", file=sys.stderr)
        return 2
    if any(not (math.isfinite(radius) and radius > 0.0) for radius in radii):
        print(f"error: --radii: every radius must be positive, got {args.radii!r}", file=sys.stderr)
        return 2
    chosen = [c for c in args.controllers.split(",") if c]
    if not chosen or any(c not in CONTROLLERS for c in chosen):
        print(f"error: --controllers: choose from {', '.join(CONTROLLERS)}, got {args.controllers!r}", file=sys.stderr)
        return 2
    results: dict[str, dict[str, dict[str, Any]]] = {}
    if args.json is not None and args.json.exists():
        results = json.loads(args.json.read_text())
    for label, name, overrides in cases(args.pair, radii):
        for controller in chosen:
            if controller in results.get(label, {}):
                continue
            try:
                figures = run_case(name, overrides, controller)
            except (ConfigError, RuntimeError, ValueError) as error:
                figures = {"error": str(error).splitlines()[0]}
            results.setdefault(label, {})[controller] = figures
            print(f"{label} / {controller}: {figures}", file=sys.stderr, flush=True)
            if args.json is not None:
                args.json.parent.mkdir(parents=True, exist_ok=True)
                args.json.write_text(json.dumps(results, indent=1))
    print(table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
