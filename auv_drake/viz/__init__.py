"""Looking at runs: Meshcat recordings, the paper's figures, system-diagram SVGs, browser checks.

- :func:`auv_drake.viz.recording.record_runs` — self-contained static Meshcat HTML of one or
  more runs (REMUS-shaped vehicles, trails, reference and nominal paths, real-time animation).
- :func:`auv_drake.viz.figures.make_figures` — PNG analogues of the paper's Figs. 3–7, the
  trigger mode and (with a synthesis result) the tube sets.
- :func:`auv_drake.viz.diagram_graph.render_diagram_svg` — a Drake diagram through Graphviz.
- :mod:`auv_drake.viz.browser` — headless Chromium screenshots (``docs/`` images).

Submodules are imported on use, so ``import auv_drake.viz`` stays cheap.
"""

__all__ = ["browser", "common", "diagram_graph", "figure_layout", "figures", "recording", "recording_camera",
           "recording_page", "recording_scene", "samples", "tube_figures"]
