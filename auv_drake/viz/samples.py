"""Synthetic inputs for visualisation demos and tests: a fake closed-loop log that carries every
optional controller signal, and a hand-made :class:`TubeSynthesis` (numbers chosen by hand)."""

from __future__ import annotations

import copy

import numpy as np

from auv_drake.simulation import SimulationLog
from auv_drake.synthesis.results import ChannelTube, TerminalSet, Tightening, TubeSynthesis, TubeTable

__all__ = ["fake_closed_loop", "hand_made_channel", "hand_made_synthesis"]


def fake_closed_loop(log: SimulationLog, name: str, offset: float = 0.3) -> SimulationLog:
    """A copy of ``log`` renamed ``name`` with every optional signal of the tube controllers."""
    fake = copy.deepcopy(log)
    fake.controller = name
    n = len(fake.time)
    fake.state = fake.state.copy()
    fake.state[:, 1] += offset
    t = fake.time
    fake.actuation = np.column_stack([10.0 + np.sin(t), 0.1 * np.sin(0.5 * t), 0.05 * np.cos(0.5 * t)])
    fake.signals = {
        "speed_command": fake.velocity + 0.01,
        "nominal_velocity": fake.velocity.copy(),
        "nominal_actuation": fake.actuation * 0.95,
        "mode": np.where(t < 2.0, 0.0, np.where(np.arange(n) % 40 < 5, 1.0, 2.0))[:, None],
        "tube_level": np.column_stack([np.full(n, 1.0), 0.5 + 0.1 * np.sin(t), np.full(n, 0.8)]),
    }
    return fake


def _table(rows: int) -> TubeTable:
    return TubeTable(rho=0.96, c_w=0.1, c_delta_u=0.01, a=np.array([0.2, 0.1]), s=np.linspace(0, 1, 5),
                     row_coefficients=np.ones(rows), row_tightening=np.zeros((5, rows)), certified=True)


def hand_made_channel(channel: str) -> ChannelTube:
    """A plausible :class:`ChannelTube` for ``channel`` (numbers chosen by hand, not synthesised)."""
    if channel == "surge":
        P, K, P_T = np.array([[400.0]]), np.array([[-30.0]]), np.array([[150.0]])
        lower, upper = np.array([0.0]), np.array([1.2])
        tl, tu = np.array([0.05]), np.array([1.15])
        u_max, u_t, r_max, r_t = 15.0, 12.0, 2.0, 1.5
    else:
        P = np.array([[2.0e4, 3.0e3], [3.0e3, 1.5e4]])
        K = np.array([[-0.5, -2.0]])
        P_T = np.array([[5.0e3, -1.0e3], [-1.0e3, 4.0e3]])
        box = (0.06, 0.11) if channel == "heading" else (0.02, 0.07)
        upper = np.array(box)
        lower = -upper
        tu = 0.6 * upper
        tl = -tu
        u_max = np.deg2rad(20.0 if channel == "heading" else 14.0)
        u_t, r_max, r_t = 0.7 * u_max, np.deg2rad(5.0), np.deg2rad(3.0)
    rows = P.shape[0] + 2
    return ChannelTube(
        channel=channel, form="vertex", lambda_=0.8, mu=2.0, K=K, P=P, gamma=1.0,
        disturbance_bound=np.full(P.shape[0], 0.01),
        tightening=Tightening(lower, upper, tl, tu, u_max, u_t, r_max, r_t),
        terminal=TerminalSet(P_T=P_T, level=1.0, K_f=K.copy()),
        tube_table=_table(rows), paper_tube_table=_table(rows), certified_fraction=0.9,
        speed_range=(0.9, 1.15),
    )


def hand_made_synthesis() -> TubeSynthesis:
    """Three hand-made channels."""
    return TubeSynthesis(surge=hand_made_channel("surge"), heading=hand_made_channel("heading"),
                         depth=hand_made_channel("depth"), key="hand-made")
