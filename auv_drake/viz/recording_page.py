"""The static HTML page of a recording: fat lines, glowing vehicles, the legend, the commands.

``Meshcat.StaticHtml()`` embeds every Meshcat command as a base64 msgpack message. The page is
rewritten command by command: every polyline becomes a screen-space "fat" line (three.js
``Line2``) of its requested pixel width, the reference paths dashed (:func:`fat_lines`; WebGL
ignores the width of plain lines), and the vehicle parts get an emissive term of their own
colour. The legend panel (:data:`LEGEND_ID`, top left) and the follow-camera script are added
before ``</body>`` (:func:`static_page`); :func:`recording_commands` decodes the embedded
commands again for checks and tests.
"""

from __future__ import annotations

import base64
import html as html_text
import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydrake.geometry import Meshcat

from auv_drake.simulation import SimulationLog
from auv_drake.viz.common import signal
from auv_drake.viz.recording_camera import FOLLOW_SCRIPT
from auv_drake.viz.recording_scene import MODE_LAMPS

__all__ = ["LEGEND_ID", "fat_lines", "legend_box", "recording_commands", "static_page"]

#: Dash and gap lengths of the reference line (m, along the path).
_DASH_M, _GAP_M = 0.5, 0.3
#: Emissive share of a vehicle's colour (keeps the shaded side of the hull bright and saturated).
_GLOW = 0.55

#: ``id`` of the legend panel in the static HTML.
LEGEND_ID = "auv-drake-legend"
_LEGEND_LEFT_PX, _LEGEND_TOP_PX, _LEGEND_WIDTH_PX, _LEGEND_ROW_PX, _LEGEND_PAD_PX = 10, 10, 290, 24, 8


def legend_box(controllers: int) -> tuple[int, int, int, int]:
    """The largest page area (``x0, y0, x1, y1`` in CSS pixels) the legend can cover.

    The panel has a fixed width and fixed row heights: a title, one row per controller and at
    most three more (reference, mode lamps, lane note). Screenshot checks leave it out when they
    count the vehicles' pixels.
    """
    rows = 1 + controllers + 3
    height = 2 * _LEGEND_PAD_PX + rows * _LEGEND_ROW_PX
    return (0, 0, _LEGEND_LEFT_PX + _LEGEND_WIDTH_PX + 4, _LEGEND_TOP_PX + height + 4)


def _css(rgb: tuple[float, float, float]) -> str:
    return "#" + "".join(f"{int(round(255 * min(1.0, max(0.0, c)))):02x}" for c in rgb)


def _legend_html(entries: list[tuple[str, tuple[float, float, float]]], lamps: bool, spacing: float) -> str:
    """The legend panel: controllers with their colours, the reference, lamps and lane note.

    The panel's ``data-controllers`` attribute lists the controllers in drawing order (JSON).
    """
    row = (f"display:flex;align-items:center;height:{_LEGEND_ROW_PX}px;overflow:hidden;"
           "white-space:nowrap;")
    swatch = "display:inline-block;flex:none;width:34px;height:12px;margin-right:10px;border-radius:6px;"
    lines = [f'<div style="{row}font-weight:bold;">controllers</div>']
    for name, rgb in entries:
        lines.append(f'<div style="{row}"><span style="{swatch}background:{_css(rgb)};"></span>'
                     f"{html_text.escape(name)}</div>")
    dashed = ("display:inline-block;flex:none;width:34px;height:0;margin-right:10px;"
              f"border-top:3px dashed {_css((0.05, 0.05, 0.10))};")
    lines.append(f'<div style="{row}"><span style="{dashed}"></span>reference path</div>')
    if lamps:
        dots = "".join(
            f'<span style="display:inline-block;width:9px;height:9px;border-radius:5px;margin-right:2px;'
            f'background:{_css((rgba.r(), rgba.g(), rgba.b()))};border:1px solid #555;"></span>'
            for _, rgba in MODE_LAMPS.values())
        lines.append(f'<div style="{row}"><span style="display:inline-block;flex:none;width:34px;'
                     f'margin-right:10px;">{dots}</span>lamp: start-up / rigid / adaptive</div>')
    if spacing > 0:
        lines.append(f'<div style="{row}font-size:12px;">lanes {spacing:.2f} m apart (display only)</div>')
    box = (f"position:fixed;left:{_LEGEND_LEFT_PX}px;top:{_LEGEND_TOP_PX}px;width:{_LEGEND_WIDTH_PX}px;"
           f"box-sizing:border-box;padding:{_LEGEND_PAD_PX}px {_LEGEND_PAD_PX + 2}px;"
           "background:rgba(255,255,255,0.88);border:1px solid #445;border-radius:6px;color:#111;"
           "font:14px/1.2 'DejaVu Sans',Arial,sans-serif;z-index:10;pointer-events:none;")
    order = html_text.escape(json.dumps([name for name, _ in entries]), quote=True)
    return (f'<div id="{LEGEND_ID}" data-controllers="{order}" style="{box}">\n  ' + "\n  ".join(lines)
            + "\n</div>\n")


_EMBEDDED = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")


def _rewrite_commands(text: str, rewrite: Callable[[dict[str, Any]], dict[str, Any] | None]) -> str:
    """Apply ``rewrite`` to every embedded command; ``None`` keeps a command unchanged."""
    import umsgpack  # u-msgpack-python, declared in pyproject.toml (meshcat uses it too)

    def replace(match: re.Match[str]) -> str:
        command = umsgpack.unpackb(base64.b64decode(match.group(1)))
        changed = rewrite(command)
        if changed is None:
            return match.group(0)
        return "data:application/octet-binary;base64," + base64.b64encode(umsgpack.packb(changed)).decode()

    return _EMBEDDED.sub(replace, text)


def _is_reference(path: str) -> bool:
    """``/reference/…`` and the lane copies ``/auv/<controller>/reference``."""
    return path.startswith("/reference/") or re.fullmatch(r"/auv/[^/]+/reference", path) is not None


def _to_fat_line(command: dict[str, Any]) -> dict[str, Any] | None:
    """A ``set_object`` of a plain polyline as the same polyline in ``Line2`` form (else ``None``)."""
    if command.get("type") != "set_object":
        return None
    data = command.get("object", {})
    obj = data.get("object", {})
    if obj.get("type") != "Line" or len(data.get("geometries", ())) != 1 or len(data.get("materials", ())) != 1:
        return None
    geometry, material = data["geometries"][0], data["materials"][0]
    position = geometry.get("data", {}).get("attributes", {}).get("position")
    if position is None:
        return None
    fat_material = {
        "uuid": material["uuid"],
        "type": "LineMaterial",
        "color": material.get("color", 0),
        "linewidth": float(material.get("linewidth", 1.0)),
        "worldUnits": False,
    }
    if material.get("transparent") or float(material.get("opacity", 1.0)) < 1.0:
        fat_material.update(transparent=True, opacity=float(material.get("opacity", 1.0)))
    if _is_reference(command["path"]):
        fat_material.update(dashed=True, dashSize=_DASH_M, gapSize=_GAP_M)
    fat = dict(data)
    fat["geometries"] = [{"uuid": geometry["uuid"], "type": "LineGeometry", "position": {"array": position["array"]}}]
    fat["materials"] = [fat_material]
    fat["object"] = {k: v for k, v in obj.items() if k in ("uuid", "name", "matrix", "visible")}
    fat["object"].update(type="Line2", geometry=geometry["uuid"], material=material["uuid"])
    return dict(command, object=fat)


def _glowing(command: dict[str, Any]) -> dict[str, Any] | None:
    """A vehicle part's ``set_object`` with an emissive term of ``_GLOW`` × its colour (else ``None``)."""
    if command.get("type") != "set_object" or not re.match(r"/auv/[^/]+/vehicle/", command.get("path", "")):
        return None
    materials = command.get("object", {}).get("materials", ())
    if not materials or any(m.get("type") != "MeshPhongMaterial" for m in materials):
        return None
    glowing = []
    for material in materials:
        colour = int(material.get("color", 0))
        channels = [(colour >> shift) & 0xFF for shift in (16, 8, 0)]
        r, g, b = (int(round(_GLOW * c)) for c in channels)
        glowing.append(dict(material, emissive=(r << 16) | (g << 8) | b))
    return dict(command, object=dict(command["object"], materials=glowing))


def fat_lines(html: str) -> str:
    """Rewrite every Meshcat polyline of a static HTML page as a ``Line2`` of the same pixel width.

    Drake's ``Meshcat.SetLine`` sends a ``THREE.Line`` with a ``LineBasicMaterial``, whose width
    WebGL ignores (always 1 px). The Meshcat viewer also understands three.js' screen-space
    ``Line2``/``LineGeometry``/``LineMaterial``; this keeps the vertices, colour, opacity and
    ``line_width`` (now honoured, in pixels) and dashes the reference paths.

    Parameters
    ----------
    html
        The text of a ``Meshcat.StaticHtml()`` page.

    Returns
    -------
    str
        The page with its lines replaced.
    """
    return _rewrite_commands(html, _to_fat_line)


def static_page(
    meshcat: Meshcat, logs: list[SimulationLog], entries: list[tuple[str, tuple[float, float, float]]],
    spacing: float, legend: bool, follow_camera: bool,
) -> str:
    """The text of the recording's page: Meshcat's static HTML rewritten, the legend and script added.

    Parameters
    ----------
    meshcat
        The Meshcat instance with the published recording and the camera set.
    logs
        The recorded runs (the legend shows the mode lamps when one of them logs ``mode``).
    entries
        Controller name and colour per run, in lane order.
    spacing
        The lane spacing (m), noted in the legend when positive.
    legend, follow_camera
        Add the legend panel, the follow-camera script.
    """
    page = _rewrite_commands(fat_lines(meshcat.StaticHtml()), _glowing)
    extra = ""
    if legend:
        lamps = any(signal(log, "mode") is not None for log in logs)
        extra += _legend_html(entries, lamps, spacing)
    if follow_camera:
        extra += FOLLOW_SCRIPT
    if extra:
        end = page.rfind("</body>")
        page = page[:end] + extra + page[end:] if end >= 0 else page + extra
    return page


def recording_commands(html: str | Path) -> list[dict[str, Any]]:
    """Decode the Meshcat commands embedded in a static HTML file (for checks and tests).

    Parameters
    ----------
    html
        The HTML text, or the path of the file.

    Returns
    -------
    list[dict]
        One msgpack-decoded command per embedded message (``set_object``, ``set_transform``,
        ``set_property``, ``set_animation``, ``set_target`` …), in file order.
    """
    import umsgpack  # u-msgpack-python, declared in pyproject.toml (meshcat uses it too)

    text = html.read_text() if isinstance(html, Path) else html
    return [umsgpack.unpackb(base64.b64decode(data)) for data in _EMBEDDED.findall(text)]
