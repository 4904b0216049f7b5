"""Parameters of the online controllers (paper Tables 1–4, with the SPEC 5/8 changes).

These dataclasses are the single source of their defaults; a scenario YAML overrides any field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["GuidanceConfig", "ChannelMpcConfig", "ControllersConfig"]


@dataclass(frozen=True)
class GuidanceConfig:
    """Kinematic LMPC (SPEC 5, paper eqs. 24–30, Table 1)."""

    ORDERED_PAIRS = (("speed_min", "speed_max"),)

    horizon: int = field(default=4, metadata={"positive": True})
    Q_eta: tuple[float, ...] = field(default=(4.4, 19.2, 5.2, 20.5, 25.5), metadata={"length": 5, "nonnegative": True})
    P_eta: tuple[float, ...] = field(default=(4.4, 19.2, 5.2, 20.5, 25.5), metadata={"length": 5, "nonnegative": True})
    Q_us: float = field(default=25.5, metadata={"nonnegative": True})
    P_us: float = field(default=25.5, metadata={"nonnegative": True})
    R_v: tuple[float, ...] = field(default=(2.0, 0.3, 5.0, 2.0, 0.1), metadata={"length": 5, "positive": True})
    increment_max: tuple[float, ...] = field(default=(0.2, 0.01, 0.01, 0.03, 0.05), metadata={"length": 5, "positive": True})
    speed_min: tuple[float, ...] = field(default=(0.0, -0.06, -0.01, -0.03, -0.08), metadata={"length": 5})
    speed_max: tuple[float, ...] = field(default=(1.2, 0.06, 0.01, 0.03, 0.08), metadata={"length": 5})
    jacobian: str = field(default="current_pose", metadata={"choices": ("current_pose", "previous_plan")})
    pose_feedback: str = field(default="measured", metadata={"choices": ("measured", "nominal")})


@dataclass(frozen=True)
class ChannelMpcConfig:
    """One channel's nominal/tube OCP (paper eqs. 14, 38; Tables 2–4)."""

    horizon: int = field(default=9, metadata={"positive": True})
    Q: tuple[float, ...] = field(default=(1.0,), metadata={"nonnegative": True})
    R_increment: float = field(default=1.0, metadata={"positive": True})
    terminal_penalty: float = field(default=1.0e3, metadata={"nonnegative": True})


@dataclass(frozen=True)
class ControllersConfig:
    """The three channels' OCP weights and the event trigger threshold (SPEC 8)."""

    surge: ChannelMpcConfig = ChannelMpcConfig(horizon=5, Q=(20.5,), R_increment=50.5)
    heading: ChannelMpcConfig = ChannelMpcConfig(horizon=9, Q=(190.5, 180.5), R_increment=50.0)
    depth: ChannelMpcConfig = ChannelMpcConfig(horizon=9, Q=(2.5, 5.5), R_increment=5.0)
    trigger_surge_step: float = field(default=0.05, metadata={"positive": True})
