"""Regenerate the suite table of ``docs/results.md`` and ``README.md`` from ``docs/suite/suite.json``.

``auv-drake compare --suite`` writes ``suite.json`` (the committed copy: ``docs/suite/``, beside
``suite.md`` and ``suite.png``); this script reads it (no simulation) and rewrites, in each target
file, the text between the marker comments ``<!-- suite:begin -->`` and ``<!-- suite:end -->``:
per scenario the steady-phase (t ≥ 30 s) maximum position deviation to the timed reference of
every controller (m) and the largest growth ratio over the controllers (last third / middle third
of the run)::

    python docs/make_results.py            # rewrite the sections
    python docs/make_results.py --check    # exit 1 if a section differs from the JSON
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
SUITE_JSON = DOCS / "suite" / "suite.json"
TARGETS = (DOCS / "results.md", DOCS.parent / "README.md")
BEGIN = "<!-- suite:begin -->"
END = "<!-- suite:end -->"


def _cell(value: float | None, digits: int) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def suite_table(suite: dict) -> str:
    """The Markdown table of the suite section (rows in the JSON's scenario order)."""
    controllers = list(suite["controllers"])
    lines = [
        "| scenario | " + " | ".join(controllers) + " | growth (max) |",
        "|---|" + "---|" * (len(controllers) + 1),
    ]
    for scenario, rows in suite["table"].items():
        deviations = [_cell(rows[c]["steady_max_position_deviation_m"], 3) if c in rows else "–"
                      for c in controllers]
        growths = [rows[c]["position_deviation_growth"] for c in controllers
                   if c in rows and rows[c]["position_deviation_growth"] is not None]
        growth = _cell(max(growths), 2) if growths else "–"
        lines.append(f"| `{scenario}` | " + " | ".join(deviations) + f" | {growth} |")
    return "\n".join(lines)


def render(text: str, table: str) -> str:
    """``text`` with the section between the markers replaced by ``table``."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f"markers {BEGIN} … {END} not found")
    return text[: start + len(BEGIN)] + "\n" + table + "\n" + text[end:]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check; exit 1 if a section differs")
    args = parser.parse_args(argv)
    table = suite_table(json.loads(SUITE_JSON.read_text(encoding="utf-8")))
    stale = []
    for path in TARGETS:
        text = path.read_text(encoding="utf-8")
        new = render(text, table)
        if new != text:
            stale.append(path)
            if not args.check:
                path.write_text(new, encoding="utf-8")
    for path in stale:
        print(f"{'differs' if args.check else 'rewrote'}: {path}")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
