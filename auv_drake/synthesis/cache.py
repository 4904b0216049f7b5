"""Per-scenario cache of synthesis results (JSON files).

Key: a hash of the scenario sections the synthesis depends on (``vehicle`` as the design model and
its ``δ̄`` only — never the ``plant`` — ``actuators``,
``disturbance``, ``synthesis``, ``controllers``, ``simulation``, ``estimator``, and ``reference``, whose
speed range sets the surge nominal's need; the online-only fields of :data:`ONLINE_ONLY` left out),
:data:`SYNTHESIS_VERSION`, and a
fingerprint of what else decides the result: the source of ``auv_drake/synthesis`` and
``auv_drake/model`` and the package's vehicle data files — so an edited algorithm or coefficient
never returns a stale cached table.
Directory: ``$AUV_DRAKE_CACHE_DIR`` if set, else ``~/.cache/auv_drake``. A corrupt or unreadable
file is ignored (recomputed); write failures are ignored too (the cache is an optimisation).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from pathlib import Path

from auv_drake.analysis.json_io import json_text
from auv_drake.scenario import Scenario, design_uncertainty
from auv_drake.synthesis.results import TubeSynthesis

__all__ = ["cache_dir", "cache_key", "cache_path", "load_cached", "store_cached"]

SECTIONS = ("vehicle", "actuators", "disturbance", "synthesis", "controllers", "simulation", "estimator", "reference")
ONLINE_ONLY = {"controllers": ("hand_back_after_breach_s",)}
"""Fields of :data:`SECTIONS` that only the online controller reads: left out of the key."""


def cache_dir() -> Path:
    """``$AUV_DRAKE_CACHE_DIR`` or ``~/.cache/auv_drake``."""
    env = os.environ.get("AUV_DRAKE_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "auv_drake"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Hash of the synthesis and model sources and the vehicle data files (read once per process)."""
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for folder, pattern in (("synthesis", "*.py"), ("model", "*.py"), ("data", "*.yaml")):
        for path in sorted((package / folder).glob(pattern)):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_key(scenario: Scenario) -> str:
    """The key of ``scenario``'s synthesis: it follows the design, not the plant — the ``vehicle``
    section enters as the design model and its ``δ̄`` (:func:`auv_drake.scenario.design_uncertainty`),
    and the ``plant`` section not at all (``docs/design.md`` §2.5)."""
    from auv_drake.synthesis.synthesize import SYNTHESIS_VERSION

    data = scenario.to_dict()
    chosen = {k: data[k] for k in SECTIONS}
    for section, names in ONLINE_ONLY.items():
        chosen[section] = {k: v for k, v in chosen[section].items() if k not in names}
    chosen["vehicle"] = {"data": scenario.vehicle.data, "design_uncertainty": design_uncertainty(scenario)}
    digest = hashlib.sha256(json.dumps(chosen, sort_keys=True).encode()).hexdigest()[:16]
    return hashlib.sha256(f"{digest}-v{SYNTHESIS_VERSION}-{code_fingerprint()}".encode()).hexdigest()[:16]


def cache_path(key: str) -> Path:
    return cache_dir() / f"synthesis-{key}.json"


def load_cached(key: str) -> TubeSynthesis | None:
    from auv_drake.synthesis.report import synthesis_from_json

    path = cache_path(key)
    try:
        data = json.loads(path.read_text())
        return synthesis_from_json(data)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def store_cached(result: TubeSynthesis) -> None:
    from auv_drake.synthesis.report import synthesis_to_json

    path = cache_path(result.key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json_text(synthesis_to_json(result), indent=None))
        tmp.replace(path)
    except OSError:
        pass
