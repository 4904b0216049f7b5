# The scenario suite of `auv-drake compare --suite`: every scenario with every controller.
name: default
scenarios: [paper, helix, line-cross-current, helix-current, lawnmower]
duration_s: 300.0
