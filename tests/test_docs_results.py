"""The generated suite table of ``docs/results.md`` and ``README.md`` (``docs/make_results.py``) matches the
committed ``docs/suite/suite.json``, and the relative links of the README and ``docs/results.md`` resolve.
No simulation: the script only reads the JSON."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _make_results():
    spec = importlib.util.spec_from_file_location("make_results", DOCS / "make_results.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("path", _make_results().TARGETS, ids=lambda p: p.name)
def test_suite_section_is_generated_from_the_committed_json(path):
    make_results = _make_results()
    table = make_results.suite_table(json.loads(make_results.SUITE_JSON.read_text(encoding="utf-8")))
    text = path.read_text(encoding="utf-8")
    assert make_results.render(text, table) == text, f"run: python docs/make_results.py ({path.name} is stale)"


def test_suite_table_has_every_scenario_and_controller():
    make_results = _make_results()
    suite = json.loads(make_results.SUITE_JSON.read_text(encoding="utf-8"))
    rows = make_results.suite_table(suite).splitlines()
    assert rows[0] == "| scenario | " + " | ".join(suite["controllers"]) + " | growth (max) |"
    assert [r.split(" | ")[0] for r in rows[2:]] == [f"| `{s}`" for s in suite["table"]]


def test_render_needs_the_markers():
    with pytest.raises(ValueError):
        _make_results().render("no markers here", "| table |")


@pytest.mark.parametrize("doc", ["README.md", "docs/results.md", "docs/architecture.md"])
def test_relative_links_resolve(doc):
    path = ROOT / doc
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    targets = re.findall(r"\]\(([^)\s]+)\)", text)
    missing = [t for t in targets
               if not re.match(r"[a-z]+:", t) and not t.startswith("#")
               and not (path.parent / t.split("#")[0]).exists()]
    assert targets and not missing, missing
