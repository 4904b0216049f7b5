"""The offline designs of a campaign's controllers: the shared design, and one synthesis per mission.

``mpc``/``rtmpc``/``atmpc`` (:data:`SYNTHESIS_CONTROLLERS`) run on an offline synthesis. In a
``--runs`` campaign one design synthesis serves every run; in a ``--missions`` campaign every drawn
mission (:class:`MissionPlan`) has its own, run in a worker by :func:`synthesize_mission`, whose
:class:`MissionDesign` feeds the mission's rows (a refusal makes them ``refused`` rows).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from auv_drake.config import ConfigError

if TYPE_CHECKING:
    from auv_drake.campaign.tasks import RunTask

__all__ = ["SYNTHESIS_CONTROLLERS", "MissionDesign", "MissionPlan", "synthesize_mission"]

#: Controllers that receive the campaign's shared design synthesis (``synthesis=`` option of
#: :func:`~auv_drake.simulation.simulate`, as ``auv_drake.compare`` passes it): one design for the
#: whole campaign, and no per-run synthesis (each run's sampled scenario would miss the cache).
SYNTHESIS_CONTROLLERS = ("mpc", "rtmpc", "atmpc")


@dataclass(frozen=True)
class MissionDesign:
    """The offline synthesis of one drawn mission (:func:`synthesize_mission`), or why there is none.

    Parameters
    ----------
    synthesis
        The mission's ``TubeSynthesis`` (``None`` when refused or failed).
    refusal
        The ``SynthesisError`` or ``ConfigError`` message: the design refused the mission.
    failure
        ``Type: message`` of any other exception of the synthesis.
    wall_time_s
        Time the synthesis took in its worker (a cache hit is fast).
    """

    synthesis: Any | None
    refusal: str = ""
    failure: str = ""
    wall_time_s: float = 0.0

    def columns(self) -> dict[str, Any]:
        """``synthesis_status`` (``ok``/``refused``/``failed``), ``synthesis_message``,
        ``synthesis_wall_time_s`` and ``synthesis_certified_fraction_{surge,heading,depth}``."""
        fractions = self.synthesis.certified_fractions() if self.synthesis is not None else {}
        status = "ok" if self.synthesis is not None else ("refused" if self.refusal else "failed")
        return {
            "synthesis_status": status,
            "synthesis_message": (self.refusal or self.failure)[:4000],
            "synthesis_wall_time_s": float(self.wall_time_s),
            **{f"synthesis_certified_fraction_{c}": float(fractions.get(c, math.nan))
               for c in ("surge", "heading", "depth")},
        }

    def unusable_row(self, controller: str) -> dict[str, Any]:
        """Status and error of a row of ``controller`` (one of :data:`SYNTHESIS_CONTROLLERS`), which
        cannot run without the synthesis: even ``mpc`` takes its terminal weights and boxes from it."""
        if self.refusal:
            return {"status": "refused",
                    "error": f"{controller} needs the mission's synthesis, which refused: {self.refusal}"[:4000]}
        return {"status": "failed", "failure_kind": "exception",
                "error": f"{controller} needs the mission's synthesis, which failed: {self.failure}"[:4000]}


def synthesize_mission(scenario_data: Mapping[str, Any]) -> MissionDesign:
    """Run :func:`auv_drake.synthesis.synthesize.synthesize` on one mission (in a worker); never raises.

    A ``SynthesisError`` or ``ConfigError`` is a refusal (``MissionDesign.refusal``), any other
    exception a failure; the certified-fraction warnings are silenced (the fractions are columns).
    """
    import warnings

    from auv_drake.config import load_dataclass
    from auv_drake.scenario import Scenario
    from auv_drake.synthesis.results import SynthesisError

    start = time.perf_counter()
    try:
        from auv_drake.synthesis.synthesize import synthesize

        scenario = load_dataclass(Scenario, dict(scenario_data))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            tubes = synthesize(scenario)
    except (SynthesisError, ConfigError) as error:
        return MissionDesign(None, refusal=str(error).strip()[:4000], wall_time_s=time.perf_counter() - start)
    except Exception as error:  # noqa: BLE001 - a failed synthesis is a result, never a lost mission
        return MissionDesign(None, failure=f"{type(error).__name__}: {error}".strip()[:4000],
                             wall_time_s=time.perf_counter() - start)
    return MissionDesign(tubes, wall_time_s=time.perf_counter() - start)


@dataclass(frozen=True)
class MissionPlan:
    """The drawn missions of a ``--missions`` campaign, by index (plain scenario mappings)."""

    missions: Mapping[int, Mapping[str, Any]]

    def write_files(self, out: Path) -> list[Path]:
        """Write ``out/missions/mission-XXXX.yaml`` (atomically) and load each back as a scenario.

        Raises
        ------
        ConfigError
            If a written file does not load (names the file and field).
        """
        import yaml

        from auv_drake.campaign.missions import mission_file_name
        from auv_drake.campaign.store import atomic_write_bytes
        from auv_drake.scenario import load_scenario

        paths = []
        for index, mission in self.missions.items():
            path = Path(out) / "missions" / mission_file_name(index)
            text = (f"# Mission {index} of an `auv-drake campaign --missions` campaign; rerun it with\n"
                    f"# auv-drake compare --scenario {path}\n"
                    + yaml.safe_dump(dict(mission), sort_keys=False, default_flow_style=None, allow_unicode=True,
                                     width=100))
            atomic_write_bytes(path, lambda tmp, text=text: Path(tmp).write_text(text, encoding="utf-8"))
            load_scenario(path)
            paths.append(path)
        return paths

    def submit(self, client: Any, tasks: list[RunTask]) -> dict[int, Any]:
        """Submit one :func:`synthesize_mission` per mission that has a pending row of a
        :data:`SYNTHESIS_CONTROLLERS` controller; returns the futures by mission index."""
        indices = sorted({t.run_id for t in tasks if t.controller in SYNTHESIS_CONTROLLERS})
        return {
            i: client.submit(synthesize_mission, dict(self.missions[i]), pure=False,
                             key=f"synthesis-{i}-{os.urandom(4).hex()}", priority=10)
            for i in indices
        }
