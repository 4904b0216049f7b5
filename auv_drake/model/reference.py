"""Reference paths: time-parametrised curves with the pose and speeds that follow them.

A shape is one small class: it gives the position ``p(t)`` and its first two derivatives; the base
class :class:`PathShape` derives the reference attitude from the tangent (``ψ_r = atan2(ẏ, ẋ)``,
``θ_r = −atan2(ż, √(ẋ² + ẏ²))``, nose down for a descending path in NED), the path speed
``|ṗ|`` and the angular rates. The reference velocity is ``v_r = (u_sr, 0, 0, q_r, r_r)`` with
``q_r = θ̇_r`` and ``r_r = ψ̇_r cos θ_r`` (the kinematics of eq. 17 inverted with ``v = w = 0``).

``u_sr`` is the path's own speed by default (``docs/design.md`` §3); ``constant_surge_speed`` restores the paper's
``u_sr = 1``.

To add a shape: subclass :class:`PathShape` with a frozen ``Parameters`` dataclass and the three
derivative methods (vectorised over an array of times), set ``extends_before_start`` to false if
the path begins at ``t = 0``, and add it to :data:`PATH_SHAPES`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

__all__ = [
    "PathShape",
    "PaperSinePath",
    "StraightLinePath",
    "HelixPath",
    "PATH_SHAPES",
    "ReferencePoint",
]


@dataclass(frozen=True)
class ReferencePoint:
    """Reference pose ``η_r`` (5) and velocity ``v_r`` (5) at one time."""

    pose: np.ndarray
    velocity: np.ndarray


class PathShape:
    """Base class: attitude and speeds from the tangent of ``p(t)``."""

    Parameters: ClassVar[type]
    #: Whether ``p(t)`` for ``t < 0`` continues the same geometry (a line, a sine, a helix), so that
    #: the path as a set includes it; false where the path begins at ``t = 0`` (the lawn-mower's
    #: first leg). Used by the path-following figures (``auv_drake.analysis.path_projection``).
    extends_before_start: ClassVar[bool] = True

    def __init__(self, parameters: object, constant_surge_speed: float | None = None) -> None:
        self.parameters = parameters
        self.constant_surge_speed = constant_surge_speed

    # The three derivatives take an array of times (K,) and return (3, K) arrays (or (3, 1),
    # broadcast over the times).
    def position(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def velocity(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def acceleration(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def speed_breakpoints(self, start_s: float, stop_s: float) -> np.ndarray:
        """Times in ``[start_s, stop_s]`` at which the path speed ``|ṗ|`` jumps (none for a smooth
        shape); arc-length integrations put a node there (``auv_drake.analysis.path_projection``)."""
        return np.zeros(0)

    def evaluate(self, t: float) -> ReferencePoint:
        """``η_r(t)`` and ``v_r(t)``."""
        pose, velocity = self.evaluate_many(np.array([float(t)]))
        return ReferencePoint(pose=pose[0], velocity=velocity[0])

    def evaluate_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``η_r`` and ``v_r`` at each of ``times`` (K,), as two (K, 5) arrays (vectorised).

        The two arrays are the halves of one (K, 10) array (:meth:`evaluate_into`).
        """
        times = np.asarray(times, float)
        out = np.empty((times.size, 10))
        self.evaluate_into(times, out)
        return out[:, :5], out[:, 5:]

    def evaluate_into(self, times: np.ndarray, out: np.ndarray) -> None:
        """Write ``(η_r, v_r)`` at each of ``times`` (K,) into ``out`` (K, 10)."""
        shape = (3, times.size)
        p, dp, ddp = self.position(times), self.velocity(times), self.acceleration(times)
        if dp.shape != shape:
            dp = np.broadcast_to(dp, shape)
        if ddp.shape != shape:
            ddp = np.broadcast_to(ddp, shape)
        horizontal_sq = dp[0] ** 2 + dp[1] ** 2
        horizontal = np.sqrt(horizontal_sq)
        psi = np.arctan2(dp[1], dp[0])
        theta = -np.arctan2(dp[2], horizontal)
        speed = np.sqrt(horizontal_sq + dp[2] ** 2)
        psi_rate = (dp[0] * ddp[1] - dp[1] * ddp[0]) / horizontal_sq
        horizontal_rate = (dp[0] * ddp[0] + dp[1] * ddp[1]) / horizontal
        theta_rate = -(horizontal * ddp[2] - dp[2] * horizontal_rate) / (speed**2)
        out[:, :3] = p.T  # (3, 1) positions broadcast over the times
        out[:, 3], out[:, 4] = theta, psi
        out[:, 5] = speed if self.constant_surge_speed is None else self.constant_surge_speed
        out[:, 6:8] = 0.0
        out[:, 8] = theta_rate
        np.multiply(psi_rate, np.cos(theta), out=out[:, 9])


class PaperSinePath(PathShape):
    """Paper eq. (41): ``x = t, y = A sin(ω t), z = c t`` (defaults A = 5 m, ω = 0.1, c = 0.01)."""

    @dataclass(frozen=True)
    class Parameters:
        forward_speed_m_s: float = field(default=1.0, metadata={"positive": True})
        amplitude_m: float = 5.0
        angular_frequency_rad_s: float = field(default=0.1, metadata={"positive": True})
        descent_rate_m_s: float = 0.01

    def position(self, t: float) -> np.ndarray:
        p = self.parameters
        return np.array(
            [
                p.forward_speed_m_s * t,
                p.amplitude_m * np.sin(p.angular_frequency_rad_s * t),
                p.descent_rate_m_s * t,
            ]
        )

    def velocity(self, t: float) -> np.ndarray:
        p = self.parameters
        w = p.angular_frequency_rad_s
        one = np.ones_like(t)
        return np.array([p.forward_speed_m_s * one, p.amplitude_m * w * np.cos(w * t), p.descent_rate_m_s * one])

    def acceleration(self, t: float) -> np.ndarray:
        p = self.parameters
        w = p.angular_frequency_rad_s
        zero = np.zeros_like(t)
        return np.array([zero, -p.amplitude_m * w * w * np.sin(w * t), zero])


class StraightLinePath(PathShape):
    """A straight line from ``start_m`` along ``direction`` at ``speed_m_s``."""

    @dataclass(frozen=True)
    class Parameters:
        start_m: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata={"length": 3})
        direction: tuple[float, ...] = field(default=(1.0, 0.0, 0.0), metadata={"length": 3})
        speed_m_s: float = field(default=1.0, metadata={"positive": True})

    def __init__(self, parameters: object, constant_surge_speed: float | None = None) -> None:
        super().__init__(parameters, constant_surge_speed)
        direction = np.asarray(self.parameters.direction, dtype=float)
        norm = np.linalg.norm(direction)
        if norm == 0.0 or np.hypot(direction[0], direction[1]) == 0.0:
            raise ValueError("reference.parameters.direction: must have a horizontal component")
        self._unit = direction / norm

    def position(self, t: np.ndarray) -> np.ndarray:
        start = np.asarray(self.parameters.start_m, float)[:, None]
        return start + self.parameters.speed_m_s * self._unit[:, None] * np.asarray(t)[None, :]

    def velocity(self, t: np.ndarray) -> np.ndarray:
        return (self.parameters.speed_m_s * self._unit)[:, None]

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        return np.zeros((3, 1))


class HelixPath(PathShape):
    """A helix about a vertical axis: radius ``R``, angular rate ``ω``, descent rate ``c``."""

    @dataclass(frozen=True)
    class Parameters:
        center_m: tuple[float, ...] = field(default=(0.0, 20.0, 0.0), metadata={"length": 3})
        radius_m: float = field(default=20.0, metadata={"positive": True})
        angular_rate_rad_s: float = 0.05
        descent_rate_m_s: float = 0.02
        initial_angle_rad: float = -np.pi / 2

    def _angle(self, t: float) -> float:
        return self.parameters.initial_angle_rad + self.parameters.angular_rate_rad_s * t

    def position(self, t: float) -> np.ndarray:
        p = self.parameters
        a = self._angle(t)
        return np.array(
            [
                p.center_m[0] + p.radius_m * np.cos(a),
                p.center_m[1] + p.radius_m * np.sin(a),
                p.center_m[2] + p.descent_rate_m_s * t,
            ]
        )

    def velocity(self, t: float) -> np.ndarray:
        p = self.parameters
        a, w = self._angle(t), p.angular_rate_rad_s
        return np.array([-p.radius_m * w * np.sin(a), p.radius_m * w * np.cos(a), p.descent_rate_m_s * np.ones_like(a)])

    def acceleration(self, t: float) -> np.ndarray:
        p = self.parameters
        a, w = self._angle(t), p.angular_rate_rad_s
        return np.array([-p.radius_m * w * w * np.cos(a), -p.radius_m * w * w * np.sin(a), np.zeros_like(a)])


class LawnmowerPath(PathShape):
    """A lawn-mower survey: straight legs joined by semicircular turns, with speed steps.

    The legs run along ±x, ``leg_length_m`` long and ``2 R`` apart (``R = turn_radius_m``), joined by
    semicircles that all turn towards +y (left, then right). The path speed alternates between
    ``speeds_m_s[0]`` and ``speeds_m_s[1]`` every ``speed_switch_period_s`` (steps, so that the event
    trigger of the tube MPC sees surge-command changes), starting with the first; the depth grows at
    ``descent_rate_m_s``. The acceleration omits the speed steps' impulses (``s̈ = 0``), which keeps
    the reference attitude rates those of the geometry.
    """

    extends_before_start: ClassVar[bool] = False  # the survey starts with its first leg at t = 0

    @dataclass(frozen=True)
    class Parameters:
        start_m: tuple[float, ...] = field(default=(0.0, 0.0, 0.0), metadata={"length": 3})
        leg_length_m: float = field(default=60.0, metadata={"positive": True})
        turn_radius_m: float = field(default=25.0, metadata={"positive": True})
        speeds_m_s: tuple[float, ...] = field(default=(1.1, 0.8), metadata={"length": 2, "positive": True})
        speed_switch_period_s: float = field(default=15.0, metadata={"positive": True})
        descent_rate_m_s: float = 0.0

    def speed_breakpoints(self, start_s: float, stop_s: float) -> np.ndarray:
        """The speed steps: multiples of ``speed_switch_period_s`` in ``[start_s, stop_s]``."""
        period = self.parameters.speed_switch_period_s
        return period * np.arange(np.ceil(start_s / period), np.floor(stop_s / period) + 1.0)

    def _arc_length(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``s(t)`` and ``ṡ(t)`` of the alternating speed profile."""
        p = self.parameters
        t = np.asarray(t, float)
        period, (v0, v1) = p.speed_switch_period_s, p.speeds_m_s
        k = np.floor(t / period)
        pairs = np.floor(k / 2.0)
        tau = t - k * period
        odd = np.mod(k, 2.0) == 1.0
        s = pairs * period * (v0 + v1) + np.where(odd, period * v0 + v1 * tau, v0 * tau)
        return s, np.where(odd, v1, v0)

    def _geometry(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position (3, K), unit tangent (3, K) and curvature vector (3, K) at arc length ``s``."""
        p = self.parameters
        L, R = p.leg_length_m, p.turn_radius_m
        arc = np.pi * R
        cycle = 2.0 * L + 2.0 * arc
        n = np.floor(s / cycle)
        r = s - n * cycle
        y0 = p.start_m[1] + 4.0 * R * n
        x = np.empty_like(s)
        y = np.empty_like(s)
        tx = np.empty_like(s)
        ty = np.empty_like(s)
        kx = np.zeros_like(s)
        ky = np.zeros_like(s)
        x0 = p.start_m[0]
        # leg east
        m = r < L
        x[m], y[m], tx[m], ty[m] = x0 + r[m], y0[m], 1.0, 0.0
        # left turn about (x0 + L, y0 + R)
        m = (r >= L) & (r < L + arc)
        a = (r[m] - L) / R  # angle turned
        x[m] = x0 + L + R * np.sin(a)
        y[m] = y0[m] + R - R * np.cos(a)
        tx[m], ty[m] = np.cos(a), np.sin(a)
        kx[m], ky[m] = -np.sin(a) / R, np.cos(a) / R
        # leg west
        m = (r >= L + arc) & (r < 2.0 * L + arc)
        d = r[m] - L - arc
        x[m], y[m], tx[m], ty[m] = x0 + L - d, y0[m] + 2.0 * R, -1.0, 0.0
        # right turn about (x0, y0 + 3R), still towards +y
        m = r >= 2.0 * L + arc
        a = (r[m] - 2.0 * L - arc) / R
        x[m] = x0 - R * np.sin(a)
        y[m] = y0[m] + 3.0 * R - R * np.cos(a)
        tx[m], ty[m] = -np.cos(a), np.sin(a)
        kx[m], ky[m] = np.sin(a) / R, np.cos(a) / R
        zeros = np.zeros_like(s)
        return np.stack([x, y, zeros]), np.stack([tx, ty, zeros]), np.stack([kx, ky, zeros])

    def position(self, t: np.ndarray) -> np.ndarray:
        s, _ = self._arc_length(t)
        pos, _, _ = self._geometry(s)
        pos[2] = self.parameters.start_m[2] + self.parameters.descent_rate_m_s * np.asarray(t, float)
        return pos

    def velocity(self, t: np.ndarray) -> np.ndarray:
        s, speed = self._arc_length(t)
        _, tangent, _ = self._geometry(s)
        out = tangent * speed
        out[2] = self.parameters.descent_rate_m_s
        return out

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        s, speed = self._arc_length(t)
        _, _, curvature = self._geometry(s)
        return curvature * speed**2


PATH_SHAPES: dict[str, type[PathShape]] = {
    "paper_sine": PaperSinePath,
    "straight_line": StraightLinePath,
    "helix": HelixPath,
    "lawnmower": LawnmowerPath,
}
