"""Names shared by the core, the nodes, the CLI and the launcher, each defined once here.

No heavy import: the launcher builds the graph from them before any node starts
(docs/performance.md).
"""

from __future__ import annotations

BASELINE_ALGORITHMS = ("static", "random")
"""The algorithms that do not learn (multicam_policy.algorithms.baselines)."""

LEARNED_ALGORITHMS = ("q3d", "c1", "c2", "c3", "jerk")
"""The A3C + ICM algorithms, each loaded from a checkpoint (multicam_policy)."""

PAPER_ALGORITHMS = BASELINE_ALGORITHMS + LEARNED_ALGORITHMS
"""The paper's seven algorithms, in its Table I order."""

PLANNER_ALGORITHMS = ("planner",)
"""Model-based algorithms beyond the paper (multicam_policy.planner): yardsticks."""

ALGORITHMS = PAPER_ALGORITHMS + PLANNER_ALGORITHMS
"""Every camera-movement algorithm, in Table I order (the paper's seven, then ours)."""

OBSERVATION_KIND = {
    "static": "image_rgb",
    "random": "image_rgb",
    "q3d": "keypoints",
    "c1": "image_r",
    "c2": "image_rg",
    "c3": "image_rgb",
    "jerk": "image_motion",
    "planner": "scene",
}
"""What each algorithm observes (multicam_sim.observations)."""

OBSERVATION_KINDS = ("image_r", "image_rg", "image_rgb", "image_motion", "keypoints", "scene")
"""Every observation kind (multicam_sim.observations builds each)."""

MODES = ("lockstep", "realtime")
"""How the graph keeps time (docs/ros_graph.md)."""

TEST_SEED = 1000
"""The test sequence (SPEC preamble): every evaluation runs on it, training never sees it."""

REWARD_TERMS = ("coverage", "staleness", "tool", "jerk_penalty", "total")
"""The terms of the reward r_e (SPEC 3), in the order of a reward row and the reward topic."""

REWARD_TOTAL_COLUMN = REWARD_TERMS.index("total")
"""The column of a reward row (T, 5) that holds the total."""
