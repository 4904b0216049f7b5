"""The offline tube sets per channel as a figure, and the tube quantities the figures draw.

:func:`plot_tube_sets` draws, per channel, the rigid tube ``Ω = {z : z' P z ≤ γ}``, the terminal
set about its centre and the original and tightened state boxes; :func:`input_tube_halfwidth` is
the rigid tube's half-width in the channel's input (eq. 11), the band of Fig. 7.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Ellipse, Rectangle

from auv_drake.synthesis.results import ChannelTube, TubeSynthesis
from auv_drake.viz.figure_layout import axes_legend, new_figure, save_figure

__all__ = ["ellipse_axes", "input_tube_halfwidth", "plot_tube_sets"]


def input_tube_halfwidth(tube: ChannelTube) -> float:
    """Half-width of the rigid tube in the channel's input: ``sqrt(γ K P⁻¹ K')`` (eq. 11).

    The synthesis records it as ``tightening.input_tube``; when that is absent (zero) it is
    computed here from ``K``, ``P`` and ``γ``.
    """
    recorded = float(getattr(tube.tightening, "input_tube", 0.0) or 0.0)
    if recorded > 0.0:
        return recorded
    K = np.atleast_2d(np.asarray(tube.K, dtype=float))
    P = np.atleast_2d(np.asarray(tube.P, dtype=float))
    return float(np.sqrt(max(0.0, tube.gamma * (K @ np.linalg.solve(P, K.T)).item())))


def ellipse_axes(P: np.ndarray, level: float) -> tuple[float, float, float]:
    """Width, height (full axes) and angle (deg) of the 2-D ellipse ``{z : z' P z ≤ level}``."""
    values, vectors = np.linalg.eigh(0.5 * (P + P.T))
    if np.any(values <= 0) or level <= 0:
        raise ValueError("ellipse_axes: P must be positive definite and the level positive")
    half = np.sqrt(level / values)
    angle = float(np.degrees(np.arctan2(vectors[1, 0], vectors[0, 0])))
    return 2.0 * float(half[0]), 2.0 * float(half[1]), angle


_CHANNEL_STATES = {
    "surge": (("u", "m/s"),),
    "heading": (("v", "m/s"), ("r", "rad/s")),
    "depth": (("w", "m/s"), ("q", "rad/s")),
}


def _plot_channel_tube(ax: Axes, tube: ChannelTube, operating_speed: float | None = None) -> None:
    P = np.atleast_2d(np.asarray(tube.P, dtype=float))
    P_T = np.atleast_2d(np.asarray(tube.terminal.P_T, dtype=float))
    names = _CHANNEL_STATES.get(tube.channel, tuple((f"x{i}", "") for i in range(P.shape[0])))
    t = tube.tightening
    if P.shape == (1, 1):
        omega = float(np.sqrt(tube.gamma / P[0, 0]))
        terminal = float(np.sqrt(tube.terminal.level / P_T[0, 0]))
        centre = 0.5 * sum(tube.speed_range) if operating_speed is None else operating_speed
        rows = (
            ("state box", t.state_lower[0], t.state_upper[0], "0.5"),
            ("tightened box", t.state_lower_tightened[0], t.state_upper_tightened[0], "tab:purple"),
            (f"ū + Ω (ū = {centre:.2f})", centre - omega, centre + omega, "tab:blue"),
            (f"X_f (x_s = {centre:.2f})", centre - terminal, centre + terminal, "tab:orange"),
        )
        for y, (label, low, high, color) in enumerate(rows):
            ax.plot([low, high], [y, y], color=color, linewidth=5, solid_capstyle="butt", label=label)
        ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize=7)
        ax.set_ylim(-0.7, len(rows) - 0.3)
        ax.set_xlabel(f"{names[0][0]} [{names[0][1]}]")
    else:
        width, height, angle = ellipse_axes(P[:2, :2], tube.gamma)
        ax.add_patch(Ellipse((0.0, 0.0), width, height, angle=angle, fill=True, alpha=0.25, color="tab:blue",
                             label="Ω = {z : z'Pz ≤ γ}"))
        tw, th, ta = ellipse_axes(P_T[:2, :2], tube.terminal.level)
        ax.add_patch(Ellipse((0.0, 0.0), tw, th, angle=ta, fill=False, linewidth=1.4, color="tab:orange",
                             label="X_f − x_s (terminal set)"))
        for low, high, color, label in (
            (t.state_lower, t.state_upper, "0.5", "state box"),
            (t.state_lower_tightened, t.state_upper_tightened, "tab:purple", "tightened box"),
        ):
            ax.add_patch(Rectangle((low[0], low[1]), high[0] - low[0], high[1] - low[1], fill=False,
                                   linestyle="--", color=color, label=label))
        span = np.array([max(abs(t.state_lower[i]), abs(t.state_upper[i]), 0.5 * max(width, height, tw, th))
                         for i in range(2)])
        ax.set_xlim(-1.1 * span[0], 1.1 * span[0])
        ax.set_ylim(-1.1 * span[1], 1.1 * span[1])
        ax.set_xlabel(f"{names[0][0]} [{names[0][1]}]")
        ax.set_ylabel(f"{names[1][0]} [{names[1][1]}]")
    ax.grid(alpha=0.3)
    ax.set_title(f"{tube.channel}: form {tube.form}, certified fraction {tube.certified_fraction:.2f}", fontsize=8)
    axes_legend(ax, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncols=2)


def plot_tube_sets(tubes: TubeSynthesis | Sequence[ChannelTube], path: Path) -> Path:
    """The tube sets per channel: Ω ellipse, terminal set (about its centre ``x_s``) and the boxes.

    Ω is ``{z : z' P z ≤ γ}`` in the error ``z = x − x̄``; the terminal set is
    ``{x : (x − x_s)' P_T (x − x_s) ≤ level}`` drawn about ``x_s = 0``. A one-state channel
    (surge) is drawn as intervals, Ω and X_f about the middle of the speed range the heading
    and depth certificates are scheduled on (of its own ``speed_range`` for a channel list).
    """
    operating_speed = None
    if isinstance(tubes, TubeSynthesis):
        channels = [tubes.surge, tubes.heading, tubes.depth]
        operating_speed = 0.5 * sum(tubes.heading.speed_range)  # the scheduled (certified) speeds
    else:
        channels = list(tubes)
    figure, axes = new_figure(1, len(channels), width=4.2 * len(channels), height=3.6)
    for ax, tube in zip(axes, channels):
        _plot_channel_tube(ax, tube, operating_speed)
    figure.suptitle("Offline tube sets per channel")
    return save_figure(figure, path)
