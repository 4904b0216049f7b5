"""Parameters of the offline tube synthesis (SPEC 7); defaults are the documented choices."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["SynthesisConfig"]


@dataclass(frozen=True)
class SynthesisConfig:
    """Offline synthesis settings (SPEC 7)."""

    ORDERED_PAIRS = (("speed_min", "speed_max"),)

    mode: str = field(default="auto", metadata={"choices": ("auto", "strict")})
    bound_scale: float = field(default=1.0, metadata={"positive": True})
    speed_min: float = field(default=0.9, metadata={"positive": True})
    speed_max: float = field(default=1.15, metadata={"positive": True})
