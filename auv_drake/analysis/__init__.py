"""Pure numerical analysis of logged runs (no Drake): path-following figures
(:mod:`auv_drake.analysis.path_following`)."""
