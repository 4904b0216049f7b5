"""Plain-data views of a :class:`~auv_drake.synthesis.results.TubeSynthesis`: JSON and a text table.

``synthesis_to_json(result)`` gives, per channel (``surge``, ``heading``, ``depth``): ``form``,
``lambda``, ``mu``, ``K``, ``P``, ``gamma`` (``Ω = {zᵀPz ≤ gamma}``), ``disturbance_bound``,
``tightened`` (state/input/rate bounds after tightening, with the originals), ``terminal``
(``P_T``, ``level``, ``K_f``), ``tube_table`` (``s`` and ``row_tightening``), ``certified_fraction``,
``speed_range``, plus the details needed to rebuild the dataclasses (``synthesis_from_json``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from auv_drake.model.channels import CHANNEL_STATES, CHANNELS
from auv_drake.synthesis.results import ChannelTube, SpeedCell, TerminalSet, Tightening, TubeSynthesis, TubeTable

__all__ = ["synthesis_to_json", "synthesis_from_json", "format_synthesis_table", "format_design", "channel_to_json"]


def _arr(x: Any) -> Any:
    return np.asarray(x, dtype=float).tolist()


def _table_json(t: TubeTable) -> dict[str, Any]:
    return {"rho": t.rho, "c_w": t.c_w, "c_delta_u": t.c_delta_u, "a": _arr(t.a), "s": _arr(t.s),
            "row_coefficients": _arr(t.row_coefficients), "row_tightening": _arr(t.row_tightening),
            "certified": t.certified, "unit": "rigid-tube units (s = 1 is the RPI set)"}


def _table_from(d: dict[str, Any]) -> TubeTable:
    return TubeTable(float(d["rho"]), float(d["c_w"]), float(d["c_delta_u"]), np.array(d["a"], float),
                     np.array(d["s"], float), np.array(d["row_coefficients"], float),
                     np.array(d["row_tightening"], float), bool(d["certified"]))


def channel_to_json(c: ChannelTube) -> dict[str, Any]:
    """One channel as JSON-ready plain data."""
    t = c.tightening
    return {
        "states": list(CHANNEL_STATES[c.channel]),
        "form": c.form,
        "lambda": c.lambda_,
        "decay": c.decay,
        "mu": c.mu,
        "mu_components": _arr(c.mu_components),
        "K": _arr(c.K),
        "P": _arr(c.P),
        "gamma": c.gamma,
        "disturbance_bound": _arr(c.disturbance_bound),
        "computed_bound": _arr(c.computed_bound),
        "bound_parts": {k: _arr(v) for k, v in c.bound_parts.items()},
        "tightened": {
            "state_lower": _arr(t.state_lower), "state_upper": _arr(t.state_upper),
            "state_lower_tightened": _arr(t.state_lower_tightened),
            "state_upper_tightened": _arr(t.state_upper_tightened),
            "input_max": t.input_max, "input_max_tightened": t.input_max_tightened,
            "rate_max": t.rate_max, "rate_max_tightened": t.rate_max_tightened,
            "state_tube": _arr(t.state_tube), "input_tube": t.input_tube, "rate_tube": t.rate_tube,
        },
        "room": _arr(c.room),
        "tube_share": _arr(c.tube_share),
        "sample_error": c.sample_error,
        "terminal": {"P_T": _arr(c.terminal.P_T), "level": c.terminal.level, "K_f": _arr(c.terminal.K_f),
                     "half_width": _arr(c.terminal.half_width), "input_bound": c.terminal.input_bound},
        "tube_table": _table_json(c.tube_table),
        "paper_tube_table": _table_json(c.paper_tube_table),
        "certified_fraction": c.certified_fraction,
        "speed_range": list(c.speed_range),
        "forms_tried": {k: (v if np.isfinite(v) else None) for k, v in c.forms_tried.items()},
        "vertices": c.vertices,
        "period": c.period,
        "input_weight": c.input_weight,
        "disturbance_columns": _arr(c.disturbance_columns),
        "disturbance_column_names": list(c.disturbance_column_names),
        "nominal_box": {"lower": _arr(c.nominal_box_lower), "upper": _arr(c.nominal_box_upper),
                        "input_max": c.nominal_input_max, "mode": c.nominal_box_mode},
        "ldi_speed_range": list(c.ldi_speed_range),
        "current_model": c.current_model,
        "schedule_speed_change": c.schedule_speed_change,
        "current_error_bound": list(c.current_error_bound),
        "binding": dict(c.binding),
    }


def synthesis_to_json(result: TubeSynthesis) -> dict[str, Any]:
    """The whole synthesis as JSON-ready plain data (``json.dumps`` works on it)."""
    out: dict[str, Any] = {"key": result.key, "certified_fraction": result.certified_fraction,
                           "wall_time_s": result.wall_time_s}
    for name in CHANNELS:
        out[name] = channel_to_json(result.channel(name))
    out["speed_cells"] = [{"speed_range": list(cell.speed_range), "certified_fraction": cell.certified_fraction,
                           "heading": channel_to_json(cell.heading), "depth": channel_to_json(cell.depth)}
                          for cell in result.speed_cells]
    out["design"] = dict(result.design)
    return out


def _channel_from(name: str, d: dict[str, Any]) -> ChannelTube:
    t = d["tightened"]
    tight = Tightening(np.array(t["state_lower"]), np.array(t["state_upper"]),
                       np.array(t["state_lower_tightened"]), np.array(t["state_upper_tightened"]),
                       float(t["input_max"]), float(t["input_max_tightened"]), float(t["rate_max"]),
                       float(t["rate_max_tightened"]), np.array(t["state_tube"]), float(t["input_tube"]),
                       float(t["rate_tube"]))
    term = d["terminal"]
    return ChannelTube(
        channel=name, form=d["form"], lambda_=float(d["lambda"]), mu=float(d["mu"]), K=np.array(d["K"]),
        P=np.array(d["P"]), gamma=float(d["gamma"]), disturbance_bound=np.array(d["disturbance_bound"]),
        tightening=tight,
        terminal=TerminalSet(np.array(term["P_T"]), float(term["level"]), np.array(term["K_f"]),
                             np.array(term["half_width"]), float(term["input_bound"])),
        tube_table=_table_from(d["tube_table"]), paper_tube_table=_table_from(d["paper_tube_table"]),
        certified_fraction=float(d["certified_fraction"]), speed_range=tuple(d["speed_range"]),
        decay=float(d["decay"]), mu_components=np.array(d["mu_components"]), room=np.array(d["room"]),
        tube_share=np.array(d["tube_share"]), sample_error=float(d["sample_error"]),
        bound_parts={k: np.array(v) for k, v in d["bound_parts"].items()},
        computed_bound=np.array(d["computed_bound"]),
        forms_tried={k: (np.inf if v is None else float(v)) for k, v in d["forms_tried"].items()},
        vertices=int(d["vertices"]), period=float(d["period"]),
        input_weight=float(d.get("input_weight", 1.0)),
        disturbance_columns=np.array(d.get("disturbance_columns", np.zeros((0, 0))), float).reshape(
            (len(d["disturbance_bound"]), -1) if d.get("disturbance_columns") else (0, 0)),
        disturbance_column_names=tuple(d.get("disturbance_column_names", ())),
        nominal_box_lower=np.array(d.get("nominal_box", {}).get("lower", []), float),
        nominal_box_upper=np.array(d.get("nominal_box", {}).get("upper", []), float),
        nominal_input_max=float(d.get("nominal_box", {}).get("input_max", 0.0)),
        nominal_box_mode=str(d.get("nominal_box", {}).get("mode", "rigid")),
        ldi_speed_range=tuple(d.get("ldi_speed_range", d["speed_range"])),
        current_model=str(d.get("current_model", "none")),
        schedule_speed_change=float(d.get("schedule_speed_change", 0.0)),
        current_error_bound=tuple(float(v) for v in d.get("current_error_bound", (0.0, 0.0))),
        binding=dict(d.get("binding", {})),
    )


def synthesis_from_json(data: dict[str, Any]) -> TubeSynthesis:
    """Inverse of :func:`synthesis_to_json`."""
    cells = tuple(SpeedCell((float(c["speed_range"][0]), float(c["speed_range"][1])),
                            _channel_from("heading", c["heading"]), _channel_from("depth", c["depth"]))
                  for c in data.get("speed_cells", ()))
    return TubeSynthesis(*(_channel_from(n, data[n]) for n in CHANNELS), key=str(data["key"]),
                         wall_time_s=float(data.get("wall_time_s", 0.0)), speed_cells=cells,
                         design=dict(data.get("design", {})))


def _fmt(v: np.ndarray, digits: int = 4) -> str:
    return "[" + ", ".join(f"{x:.{digits}g}" for x in np.ravel(v)) + "]"


def format_synthesis_table(result: TubeSynthesis) -> str:
    """A readable per-channel summary (form, λ, μ, K, γ, tube share of each row, fraction, speeds)."""
    from auv_drake.synthesis.binding import ROW_NAMES

    lines = [f"offline tube synthesis (key {result.key}; certified fraction {result.certified_fraction:.3f})"]
    for name in CHANNELS:
        c = result.channel(name)
        t = c.tightening
        lines.append("")
        lines.append(f"{name} ({', '.join(CHANNEL_STATES[name])}): form {c.form}, lambda {c.lambda_:.4g}, "
                     f"decay {c.decay:.4g}, mu {c.mu:.4g}, gamma {c.gamma:.4g}, "
                     f"certified fraction {c.certified_fraction:.3f}, speed range "
                     f"{c.speed_range[0]:g}-{c.speed_range[1]:g} m/s")
        if result.speed_cells and name != "surge":
            lines.append("  one certificate over the whole schedule, for comparison: the tube controllers run the "
                         "speed cells' certificates (table at the end)")
        lines.append(f"  K = {_fmt(c.K)}   P = {_fmt(c.P)}")
        lines.append(f"  disturbance bound (force/row) {_fmt(c.disturbance_bound)}; computed {_fmt(c.computed_bound)}")
        if c.disturbance_column_names:
            lines.append(f"  disturbance columns {', '.join(c.disturbance_column_names)}; current model "
                         f"{c.current_model} (error along/across the body <= {c.current_error_bound[0]:.3g}/"
                         f"{c.current_error_bound[1]:.3g} m/s); LDI speeds {c.ldi_speed_range[0]:.4g}-"
                         f"{c.ldi_speed_range[1]:.4g} m/s")
        if c.nominal_box_lower.size:
            lines.append(f"  nominal box (every tube mode; {c.nominal_box_mode}): "
                         f"{_fmt(c.nominal_box_lower)} .. {_fmt(c.nominal_box_upper)}, "
                         f"|u| <= {c.nominal_input_max:.4g}")
        lines.append("  row       bound          tightened        tube      room    tube/room")
        names = ROW_NAMES[name]
        n = len(CHANNEL_STATES[name])
        for i in range(n):
            lines.append(f"  {names[i]:<6} [{t.state_lower[i]:8.4g},{t.state_upper[i]:8.4g}]  "
                         f"[{t.state_lower_tightened[i]:8.4g},{t.state_upper_tightened[i]:8.4g}]  "
                         f"{t.state_tube[i]:8.4g}  {c.room[i]:8.4g}  {c.tube_share[i]:7.1%}")
        lines.append(f"  {names[n]:<6} {t.input_max:17.4g}  {t.input_max_tightened:17.4g}  {t.input_tube:8.4g}  "
                     f"{c.room[n]:8.4g}  {c.tube_share[n]:7.1%}")
        lines.append(f"  {names[n + 1]:<6} {t.rate_max:17.4g}  {t.rate_max_tightened:17.4g}  {t.rate_tube:8.4g}  "
                     f"{c.room[n + 1]:8.4g}  {c.tube_share[n + 1]:7.1%}")
        tried = ", ".join(f"{k}: {'no certificate' if not np.isfinite(v) else f'{v:.0%}'}"
                          for k, v in c.forms_tried.items())
        lines.append(f"  forms tried (largest tube/room at search box): {tried}")
        lines.append(f"  terminal: level {c.terminal.level:.4g}, K_f {_fmt(c.terminal.K_f)}, "
                     f"P_T {_fmt(c.terminal.P_T)}")
        lines.append(f"  flexible tube s_k (certified, rho {c.tube_table.rho:.4f}): {_fmt(c.tube_table.s, 3)}")
        lines.append(f"  flexible tube s_k (paper constants, UNCERTIFIED): {_fmt(c.paper_tube_table.s, 3)}")
    if result.speed_cells:
        lines.append("")
        lines.append(f"speed cells ({len(result.speed_cells)}; the online controller runs heading and depth on "
                     "the cell of the surge speed):")
        lines.append("  cell  speed range (m/s)  fraction heading  depth   nominal |r| <=  nominal |w| <=")
        for i, cell in enumerate(result.speed_cells):
            r_max = float(cell.heading.nominal_box_upper[1]) if cell.heading.nominal_box_upper.size else float("nan")
            w_max = float(cell.depth.nominal_box_upper[0]) if cell.depth.nominal_box_upper.size else float("nan")
            lines.append(f"  {i:<4}  {cell.speed_range[0]:6.4f}-{cell.speed_range[1]:6.4f}    "
                         f"{cell.heading.certified_fraction:13.3f}  {cell.depth.certified_fraction:5.3f}"
                         f"   {r_max:14.4g}  {w_max:14.4g}")
    lines.append("")
    lines.append(f"wall time {result.wall_time_s * 1e3:.1f} ms{' (cached)' if result.from_cache else ''}")
    return "\n".join(lines)


def format_design(result: TubeSynthesis) -> str:
    """How the design followed from the mission (:attr:`TubeSynthesis.design`), what binds each
    channel's certificate and where the timetable is infeasible, as text."""
    design = result.design or {}
    lines = ["design from the mission (derived unless marked override):"]
    for choice in design.get("choices", ()):
        value = choice["value"]
        shown = _fmt(value) if isinstance(value, list) else (f"{value:.4g}" if isinstance(value, float) else value)
        lines.append(f"  {choice['field']:<40} {shown!s:<22} {choice['reason']}")
    lines.append("what binds each certificate (the smallest fraction over the speed cells):")
    for name in CHANNELS:
        tubes = ([cell.channel(name) for cell in result.speed_cells] if result.speed_cells and name != "surge"
                 else [result.channel(name)])
        tube = min(tubes, key=lambda t: t.certified_fraction)
        message = tube.binding.get("message", "") if tube.binding else ""
        lines.append(f"  {name:<8} fraction {tube.certified_fraction:.3f}: {message}")
    issues = design.get("feasibility", ())
    if issues:
        lines.append("timetable feasibility:")
        lines += [f"  {issue['message']}" for issue in issues]
    return "\n".join(lines)
