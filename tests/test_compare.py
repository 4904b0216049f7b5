"""``summary.md`` is built from the measured numbers: contrived metric sets (plain dicts, no simulation)
fed into :func:`auv_drake.compare.analysis_notes` and :func:`auv_drake.compare.summary_markdown` must
change the sentences they produce."""

from __future__ import annotations

import copy
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from auv_drake.compare import analysis_notes, summary_markdown
from auv_drake.scenario import load_scenario

CHANNELS = ("surge", "heading", "depth")


def _phase(start: float, position: float, pitch: float, yaw: float, course: float, at: float) -> dict[str, Any]:
    return {
        "start_s": start,
        "max_position_deviation_m": position,
        "max_position_deviation_time_s": at,
        "max_axis_deviation_m": {"x": 0.8 * position, "y": 0.5 * position, "z": 0.01},
        "max_pitch_deviation_deg": pitch,
        "max_yaw_deviation_deg": yaw,
        "max_course_deviation_deg": course,
    }


def _metrics(name: str, tracking: float, steady: float, pitch: float = 0.2, yaw: float = 1.5,
             course: float = 1.0, tube: bool = True, speed_fraction: float = 1.0, switches: int = 0,
             state_violations: int = 0, duration: float = 100.0, yaw_rate_need: float = 0.05) -> dict[str, Any]:
    """A ``metrics.json``-like dict with the figures ``compare`` reads."""
    m: dict[str, Any] = {
        "controller": name,
        "duration_s": duration,
        "disturbance_scale": 1.0,
        "max_position_deviation_m": tracking + 1.0,
        "tracking_phase": _phase(10.0, tracking, pitch, yaw, course, 10.0),
        "steady_phase": _phase(30.0, steady, pitch, yaw, course, 50.0),
        "step_time_ms": {"mean": 1.0, "median": 0.9, "p99": 2.0, "max": 3.0},
        "realtime_factor": 30.0,
        "qp_failures": 0,
        "fallbacks": 0,
        "reference": {"max_yaw_rate_rad_s": yaw_rate_need, "max_pitch_rate_rad_s": 0.01,
                      "min_surge_speed_m_s": 1.0, "max_surge_speed_m_s": 1.118},
    }
    if not tube:
        return m
    tube_steps = 0 if name == "mpc" else 1800
    m.update({
        "certified_fraction": {c: 1.0 for c in CHANNELS},
        "constraint_violations": {"state": state_violations, "input": 0, "rate": 0},
        "controlled_steps": 1900,
        "tube_containment": {c: (None if name == "mpc" else 1.0) for c in CHANNELS},
        "trigger": {
            "startup_steps": 2001 - tube_steps,
            "rigid_steps": tube_steps if name == "rtmpc" else tube_steps // 2,
            "adaptive_steps": 0 if name == "rtmpc" else tube_steps - tube_steps // 2,
            "switches": switches,
            "switches_to_rigid": switches // 2,
            "switches_to_adaptive": switches - switches // 2,
        },
        "certificate": {
            "tube_steps": tube_steps,
            "speed_range_m_s": [0.96, 1.16],
            "preconditions": {
                "speed_range": speed_fraction if tube_steps else None,
                "nominal_box": {c: (1.0 if tube_steps else None) for c in CHANNELS},
                "nominal_input": {c: (1.0 if tube_steps else None) for c in CHANNELS},
                "hold_error": None,
                "note": "hold_error: by simulation",
            },
            "nominal_max_abs": {
                "surge": {"state": [1.1], "input": 10.0},
                "heading": {"state": [0.02, 0.055], "input": 0.1},
                "depth": {"state": [0.01, 0.01], "input": 0.05},
            } if tube_steps else {c: None for c in CHANNELS},
        },
    })
    return m


def _fake_synthesis(heading_fraction: float = 1.0, yaw_rate_bound: float = 0.055) -> SimpleNamespace:
    """The attributes of ``TubeSynthesis`` that ``analysis_notes`` reads."""

    def channel(name: str) -> SimpleNamespace:
        n = 1 if name == "surge" else 2
        upper = np.full(n, 1.16) if name == "surge" else np.array([0.05, yaw_rate_bound])
        tightening = SimpleNamespace(
            state_lower_tightened=-upper, state_upper_tightened=upper, input_max=15.0 if name == "surge" else 0.24,
            input_max_tightened=12.0 if name == "surge" else 0.2, rate_max=2.0, rate_max_tightened=1.2,
        )
        return SimpleNamespace(
            tightening=tightening,
            tube_share=np.full(n + 2, 0.5),
            certified_fraction=heading_fraction if name == "heading" else 1.0,
            paper_tube_table=SimpleNamespace(rho=0.5, c_delta_u=0.01, s=np.array([0.0, 0.06]), certified=False),
            speed_range=(0.96, 1.16),
        )

    fractions = {"surge": 1.0, "heading": heading_fraction, "depth": 1.0}
    return SimpleNamespace(channel=channel, certified_fractions=lambda: dict(fractions),
                           certified_fraction=min(fractions.values()), speed_cells=())


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("paper")


def _runs(order: tuple[float, float, float], **kw: Any) -> dict[str, dict[str, Any]]:
    mpc, rtmpc, atmpc = order
    return {
        "mpc": _metrics("mpc", mpc, mpc / 2, **kw),
        "rtmpc": _metrics("rtmpc", rtmpc, rtmpc / 2, **kw),
        "atmpc": _metrics("atmpc", atmpc, atmpc / 2, **kw),
        "ilos-pid": _metrics("ilos-pid", 0.5, 0.3, **{**kw, "tube": False}),
    }


def _text(scenario, metrics, synthesis=None) -> str:
    return summary_markdown(scenario, metrics, analysis_notes(scenario, metrics, synthesis))


def test_position_ordering_follows_the_measured_numbers(scenario) -> None:
    paper_like = _text(scenario, _runs((0.30, 0.20, 0.10)))
    reversed_ = _text(scenario, _runs((0.10, 0.20, 0.30)))
    assert "Tracking phase (t ≥ 10 s), position: holds: measured atmpc (0.100) < rtmpc (0.200) < mpc (0.300)" \
        in paper_like
    assert "Tracking phase (t ≥ 10 s), position: does not hold: measured mpc (0.100) < rtmpc (0.200) < atmpc" \
        in reversed_
    # ties at the shown precision are not a strict ordering
    tied = _text(scenario, _runs((0.2001, 0.2002, 0.2)))
    assert "position: does not hold: measured atmpc (0.200) ≈ mpc (0.200) ≈ rtmpc (0.200)" in tied
    # ilos-pid is ranked among every controller, not in the paper's claim
    assert "Every controller, tracking phase position (not in the paper: `ilos-pid`): atmpc (0.100) < rtmpc" \
        in paper_like
    assert "`ilos-pid` (no tube, no paper figures): tracking-phase position rank 4 of 4 (0.500 m)" in paper_like


def test_pitch_sentence_depends_on_the_pitch_measured(scenario) -> None:
    small = "\n".join(analysis_notes(scenario, _runs((0.3, 0.2, 0.1), pitch=0.1), None))
    large = "\n".join(analysis_notes(scenario, _runs((0.3, 0.2, 0.1), pitch=5.0), None))
    assert "All are below the paper's smallest pitch figure (0.57°)" in small
    assert "below the paper's smallest" not in large
    assert "All are above the paper's largest pitch figure (3.45°)" in large
    mixed = _runs((0.3, 0.2, 0.1))
    mixed["mpc"]["steady_phase"]["max_pitch_deviation_deg"] = 3.4
    text = "\n".join(analysis_notes(scenario, mixed, None))
    assert "`mpc` within 0.57–3.45°" in text and "`rtmpc`, `atmpc`, `ilos-pid` below 0.57°" in text


def test_paper_figure_is_compared_with_the_steady_phase(scenario) -> None:
    below = _runs((0.3, 0.2, 0.06))  # atmpc steady 0.03
    above = _runs((0.3, 0.2, 0.4))  # atmpc steady 0.2
    text_below = "\n".join(analysis_notes(scenario, below, _fake_synthesis()))
    text_above = "\n".join(analysis_notes(scenario, above, _fake_synthesis(heading_fraction=0.8)))
    assert "steady-phase position maximum, 0.030 m (0.8 × the paper's 0.04 m), is below the paper's figure" \
        in text_below
    assert "with every channel certified for the whole bound" in text_below
    assert "0.200 m (5.0 × the paper's 0.04 m), is above the paper's figure" in text_above
    assert "not certified for the whole bound in every channel" in text_above
    assert "Heading is certified for only part of the bound" in text_above
    assert "Every channel is certified for the whole computed bound" in text_below


def test_path_yaw_rate_need_comes_from_the_reference(scenario) -> None:
    gentle = "\n".join(analysis_notes(scenario, _runs((0.3, 0.2, 0.1), yaw_rate_need=0.03), _fake_synthesis()))
    sharp = "\n".join(analysis_notes(scenario, _runs((0.3, 0.2, 0.1), yaw_rate_need=0.08), _fake_synthesis()))
    assert "The path needs up to |r_r| = 0.030 rad/s, 55% of that bound" in gentle
    assert "The path needs up to |r_r| = 0.080 rad/s, more than that bound" in sharp
    assert "≈ 0.05 rad/s" not in gentle + sharp
    assert "`rtmpc` 0.055 rad/s (on the bound)" in gentle


def test_robustness_and_preconditions_are_the_measured_ones(scenario) -> None:
    clean = _runs((0.3, 0.2, 0.1))
    dirty = _runs((0.3, 0.2, 0.1), speed_fraction=0.25, switches=7)
    dirty["mpc"]["constraint_violations"]["state"] = 12
    dirty["atmpc"]["constraint_violations"]["state"] = 3
    text_clean, text_dirty = _text(scenario, clean), _text(scenario, dirty)
    assert "measured state-box violations: none" in text_clean
    assert "`mpc` on 12 of 1900 counted steps; `atmpc` on 3 of 1900 counted steps; `rtmpc` on none" in text_dirty
    assert "The input and rate counts are structural" in text_clean and "The state count is the measured one" \
        in text_clean
    assert "m/s on 100.0 %" in text_clean and "m/s on 25.0 %" in text_dirty
    assert "| atmpc | 0 / 0 / 0 |" in text_clean and "| atmpc | 3 / 0 / 0 |" in text_dirty
    assert "| 7 (3 / 4) |" in text_dirty and "| 0 (0 / 0) |" in text_clean
    assert "7 switches (3 to rigid, 4 to adaptive)" in text_dirty
    # mpc has no tube-mode steps: no preconditions line
    assert "- `mpc`, " not in text_clean and "- `rtmpc`, 1800 tube-mode steps" in text_clean


def test_course_deviation_beside_yaw(scenario) -> None:
    runs = _runs((0.3, 0.2, 0.1), yaw=2.5, course=1.25)
    text = _text(scenario, runs)
    assert "| yaw (°) tracking | paper | course (°) tracking |" in text
    assert "| 2.50 | 0.45 | 1.25 |" in text  # atmpc: yaw, the paper's yaw, course
    assert "the course follows the tangent more closely than the yaw" in text
    straight = _text(scenario, _runs((0.3, 0.2, 0.1), yaw=1.0, course=1.0))
    assert "the course follows the tangent more closely" not in straight


def test_short_runs_and_controllers_without_tube_do_not_crash(scenario) -> None:
    short = _runs((0.3, 0.2, 0.1), duration=20.0)
    for m in short.values():
        m["steady_phase"] = {"start_s": 30.0}  # what compute_metrics gives for a run shorter than 30 s
    text = _text(scenario, short, _fake_synthesis())
    assert "Steady phase (t ≥ 30 s), position: not measured" in text
    assert "the run ends before the steady phase (t ≥ 30 s)" in text
    assert "is not compared with the paper's 0.04 m" in text
    very_short = copy.deepcopy(short)
    for m in very_short.values():
        m["tracking_phase"] = {"start_s": 10.0}
    text = _text(scenario, very_short, _fake_synthesis())
    assert "ends before the tracking phase (t ≥ 10 s): no phase figures" in text
    only_baseline = {"ilos-pid": _metrics("ilos-pid", 0.5, 0.3, tube=False)}
    text = _text(scenario, only_baseline, _fake_synthesis())
    assert "| ilos-pid | – / – / – | – / – / – |" in text
    assert "not measured (no figure for `atmpc`, `rtmpc`, `mpc`)" in text
    assert "Not counted (no offline synthesis behind the controller): `ilos-pid`." in text


def test_speed_cell_sentence_follows_the_measured_switches_and_speed_precondition(scenario):
    """With speed cells the summary states each tube controller's switches, the cells it used and
    whether the active cell's speed range held; the numbers come from the metrics."""
    ranges = [[0.78, 0.95], [0.86, 1.03], [0.94, 1.1]]

    def runs(switches: int, steps: list[int], speed_fraction: float) -> dict[str, dict[str, Any]]:
        out = {"rtmpc": _metrics("rtmpc", 0.03, 0.02, speed_fraction=speed_fraction)}
        out["rtmpc"]["certificate"]["speed_cells"] = {"speed_ranges_m_s": ranges, "tube_steps": steps,
                                                      "switches": switches}
        return out

    calm = "\n".join(analysis_notes(scenario, runs(2, [0, 1700, 100], 1.0), None))
    busy = "\n".join(analysis_notes(scenario, runs(9, [600, 600, 600], 0.97), None))
    assert "Speed cells, `rtmpc`: 2 switches between 3 cells" in calm
    assert "0.78–0.95 m/s" not in calm and "0.86–1.03 m/s: 1700" in calm
    assert "held on every tube step" in calm
    assert "9 switches" in busy and "0.78–0.95 m/s: 600" in busy and "held on 97.0 % of the tube steps" in busy
    one_cell = runs(0, [1800], 1.0)
    one_cell["rtmpc"]["certificate"]["speed_cells"]["speed_ranges_m_s"] = [[0.78, 1.26]]
    assert "Speed cells" not in "\n".join(analysis_notes(scenario, one_cell, None))
