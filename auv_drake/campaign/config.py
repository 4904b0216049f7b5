"""What a campaign runs: :class:`CampaignConfig` (the ``auv-drake campaign`` flags, checked) and
the divergence check :class:`SanityBounds`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from auv_drake.campaign.sampling import SamplingBounds
from auv_drake.config import ConfigError

__all__ = ["CampaignConfig", "SanityBounds"]


@dataclass(frozen=True)
class SanityBounds:
    """Beyond these the state is called diverged even if it is finite.

    Parameters
    ----------
    position_error_m
        Largest admissible Euclidean position error (m).
    velocity
        Largest admissible magnitude of any body velocity component (m/s or rad/s).
    """

    position_error_m: float = 1000.0
    velocity: float = 50.0


@dataclass(frozen=True)
class CampaignConfig:
    """What a campaign runs (the ``auv-drake campaign`` flags).

    Parameters
    ----------
    runs
        Number of sampled runs ``N`` (``run_id = 0 … N−1``) of ``scenario``; each runs every
        controller. Exactly one of ``runs`` and ``missions`` is given.
    missions
        Number of drawn missions ``N`` (``run_id`` = mission index ``0 … N−1``,
        :mod:`auv_drake.campaign.missions`); ``scenario``, ``scale``, ``bound`` and ``bounds`` are
        not used: each mission is its own scenario with its own synthesis.
    controllers
        Controller names (:data:`auv_drake.simulation.CONTROLLERS`).
    out
        Campaign folder.
    scenario
        Scenario name or YAML path (the nominal experiment the runs perturb).
    seed
        Campaign seed.
    scale
        Multiplies the disturbance budget (``--scale``).
    duration_s
        Simulated seconds per run (``None``: the scenario's).
    workers
        Local worker processes (ignored when ``scheduler`` is given).
    scheduler
        Address of an existing Dask scheduler, e.g. ``tcp://10.0.0.2:8786``.
    bound
        Disturbance budget: ``auto`` (certified fractions when the synthesis is importable),
        ``certified`` (required) or ``scenario`` (the scenario's amplitudes); see
        :mod:`auv_drake.campaign.sampling`.
    retry
        Which stored ``failed`` rows a resumed campaign reruns: ``crashed`` (worker deaths only),
        ``all`` or ``none``.
    consolidate_every
        Rewrite ``runs.parquet`` after this many new rows.
    bounds, sanity
        Sampling ranges and the divergence check.
    progress
        Show a tqdm progress bar on stderr.
    """

    runs: int | None = None
    controllers: tuple[str, ...] = ("mpc", "rtmpc", "atmpc")
    out: str = "results/campaign"
    scenario: str = "paper"
    seed: int = 0
    scale: float = 1.0
    duration_s: float | None = None
    workers: int = 2
    scheduler: str | None = None
    retry: str = "crashed"
    bound: str = "auto"
    consolidate_every: int = 20
    bounds: SamplingBounds = field(default_factory=SamplingBounds)
    sanity: SanityBounds = field(default_factory=SanityBounds)
    progress: bool = True
    missions: int | None = None

    def __post_init__(self) -> None:
        if self.runs is not None and self.missions is not None:
            raise ConfigError("--runs and --missions: give one or the other, not both")
        if self.runs is None and self.missions is None:
            raise ConfigError("--runs or --missions: give the number of sampled runs or of drawn missions")
        for flag, value in (("--runs", self.runs), ("--missions", self.missions)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ConfigError(f"{flag}: must be a positive integer, got {value!r}")
        if not self.controllers or any(not c for c in self.controllers):
            raise ConfigError(f"--controllers: need at least one controller name, got {self.controllers!r}")
        if len(set(self.controllers)) != len(self.controllers):
            raise ConfigError(f"--controllers: duplicate names in {','.join(self.controllers)}")
        if not (math.isfinite(self.scale) and self.scale >= 0):
            raise ConfigError(f"--scale: must be a non-negative finite number, got {self.scale!r}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ConfigError(f"--duration: must be a positive finite number, got {self.duration_s!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ConfigError(f"--workers: must be a positive integer, got {self.workers!r}")
        if self.scheduler is not None and "://" not in self.scheduler:
            raise ConfigError(f"--scheduler: expected an address like tcp://HOST:PORT, got {self.scheduler!r}")
        if self.retry not in ("crashed", "all", "none"):
            raise ConfigError(f"--retry: must be crashed, all or none, got {self.retry!r}")
        if self.bound not in ("auto", "certified", "scenario"):
            raise ConfigError(f"--bound: must be auto, certified or scenario, got {self.bound!r}")
        if self.consolidate_every < 1:
            raise ConfigError(f"consolidate_every: must be positive, got {self.consolidate_every!r}")
