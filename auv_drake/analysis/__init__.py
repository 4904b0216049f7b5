"""Pure numerical analysis of logged runs (no Drake): the projection onto the path
(:mod:`auv_drake.analysis.path_projection`) and the path-following figures
(:mod:`auv_drake.analysis.path_following`)."""
