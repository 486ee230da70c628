"""Names shared by the core, the nodes and the launcher, with no heavy import (the
launcher builds the graph from them before any node starts: docs/performance.md)."""

from __future__ import annotations

ALGORITHMS = ("static", "random", "q3d", "c1", "c2", "c3", "jerk")
"""The camera-movement algorithms, in Table I order."""

OBSERVATION_KIND = {
    "static": "image_rgb",
    "random": "image_rgb",
    "q3d": "keypoints",
    "c1": "image_r",
    "c2": "image_rg",
    "c3": "image_rgb",
    "jerk": "image_motion",
}
"""What each algorithm observes (multicam_sim.observations)."""

MODES = ("lockstep", "realtime")
"""How the graph keeps time (docs/ros_graph.md)."""
