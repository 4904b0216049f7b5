"""What each design lever buys on a disturbance whose rows have their own frequencies and phases.

A helix of radius 30 m at 1 m/s in still water, δ_CD = 0.2, the paper's amplitudes with one
frequency and phase per row (0.4, 0.9, 1.3, 0.7, 1.1 rad/s; 0–4 rad): the certificate must cover
each row's own waveform (one disturbance column per row, a box) instead of one shared direction.
Prints heading and depth certified fractions for: one certificate at the largest state box; the box
searched; speed cells at the largest box; both (the default design, ``docs/design.md`` §14); and,
for reference, the same mission with the rows sharing the paper's waveform::

    python benchmarks/disturbance_levers.py
"""

from __future__ import annotations

import dataclasses
import time
import warnings

from auv_drake.config import load_dataclass
from auv_drake.scenario import Scenario
from auv_drake.synthesis.mission import resolve_design
from auv_drake.synthesis.synthesize import synthesize

MISSION = {
    "name": "helix-independent-rows",
    "vehicle": {"delta_cd": 0.2},
    "initial": {"yaw_deg": 0.0},
    "reference": {"shape": "helix", "parameters": {"center_m": [0.0, 30.0, 0.0], "radius_m": 30.0,
                                                    "angular_rate_rad_s": 0.0333333, "descent_rate_m_s": 0.02}},
    "disturbance": {"angular_frequency_rad_s": [0.4, 0.9, 1.3, 0.7, 1.1], "phase_rad": [0.0, 1.0, 2.0, 3.0, 4.0]},
    "simulation": {"duration_s": 100.0},
}

#: (label, synthesis overrides)
LEVERS = (
    ("one certificate, largest box", {"speed_cells": 1, "state_box_scales": (1.0,)}),
    ("one certificate, box searched", {"speed_cells": 1}),
    ("speed cells, largest box", {"state_box_scales": (1.0,)}),
    ("speed cells and box searched (default)", {}),
)


def main() -> None:
    base = resolve_design(load_dataclass(Scenario, MISSION))
    shared = base.replace(disturbance=dataclasses.replace(base.disturbance, angular_frequency_rad_s=(1.0,) * 5,
                                                          phase_rad=(0.0,) * 5))
    print("| design | heading | depth | cells | heading box | synthesis (s) |")
    print("|---|---|---|---|---|---|")
    cases = [(label, base, changes) for label, changes in LEVERS]
    cases.append(("rows sharing one waveform, default design", shared, {}))
    for label, scenario, changes in cases:
        trial = scenario.replace(synthesis=dataclasses.replace(scenario.synthesis, **changes))
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = synthesize(trial, use_cache=False)
        fractions = result.certified_fractions()
        box = next(c["value"] for c in result.design["choices"] if c["field"] == "synthesis.heading_state_max")
        print(f"| {label} | {fractions['heading']:.3f} | {fractions['depth']:.3f} | {max(len(result.speed_cells), 1)} "
              f"| {box[0]:.3g}, {box[1]:.3g} | {time.perf_counter() - start:.1f} |")


if __name__ == "__main__":
    main()
