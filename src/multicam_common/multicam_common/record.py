"""The run record: one run, frame by frame, whichever way it was run.

The in-process episode (``multicam_sim.episode.run_episode``) and the bag reader
(``multicam_metrics.bags.read_run``) both produce a :class:`RunRecord`; the metrics
(``multicam_metrics.summary``, ``reports.table``, ``reports.figures``) take one. The
lockstep graph's bag and the in-process episode of the same algorithm and seed give
records whose arrays are equal to the last digit (docs/ros_graph.md). No rclpy import.

Counts of frames have two names that never mix: :attr:`RunRecord.frames_present` (the
frames the arrays hold, T) and :attr:`RunRecord.frames_requested` (what the episode was
asked for; a bag cut short by a crash holds fewer).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class RunRecord:
    """Per-frame arrays of one run (T frames). Units: mm, frames; ``dt_s`` in seconds.

    Attributes:
        algorithm, seed: what ran (``"unknown"`` / -1 if a bag does not say).
        dt_s: the frame period, 1 / fps.
        camera_wall_mm: (T, 3, 2) camera wall coordinates.
        n_views: (T, rows, cols) uint8, cameras seeing each tissue point.
        tool_weight: (T, rows, cols) uint8, the state's B channel (weight = B / 255).
        actions: (T, 6) mm steps (dx1, dy1, ..., dy3) taken *from* frame t (last row 0).
        reward: (T, 5) the reward terms of frame t, in ``multicam_common.names.REWARD_TERMS`` order.
        tool_tip_mm: (T, 3).
        frames_requested: the frames the episode was asked for (0: not known, as many
            as present).
        clamped: (T, 3) bool, a camera's move was clamped (in-process runs only).
        config: the scene config the run used (``SceneConfig.to_dict()``), if known.
        complete: False for a bag that was not closed (read up to its last chunk).
        partial: the run was cut short on purpose (flagged in reports).
        warnings: everything odd found while reading (missing frames, not closed, ...).
        metrics_online: per frame the ``/multicam/metrics`` values (a bag that has them).
        health: per frame the ``/multicam/health`` values, ``camera<i>_<reason>`` of each
            camera that held ([]: not recorded, or an in-process run, where none holds).
        rejected: messages a bag reader skipped, topic -> reason -> count ({}: none).
        node_rejected: what the graph's nodes rejected while it ran (their last
            ``input_rejected_<topic>_<reason>`` on /diagnostics), node -> key -> count.
        path: the bag the run was read from (None: in-process).
        topics: a bag's topics, name -> ``multicam_metrics.bags.TopicInfo``.
    """

    algorithm: str
    seed: int
    dt_s: float
    camera_wall_mm: np.ndarray
    n_views: np.ndarray
    tool_weight: np.ndarray
    actions: np.ndarray
    reward: np.ndarray
    tool_tip_mm: np.ndarray
    frames_requested: int = 0
    clamped: np.ndarray | None = None
    config: dict[str, Any] = field(default_factory=dict)
    complete: bool = True
    partial: bool = False
    warnings: list[str] = field(default_factory=list)
    metrics_online: list[dict[str, float]] = field(default_factory=list)
    health: list[dict[str, float]] = field(default_factory=list)
    rejected: dict[str, dict[str, int]] = field(default_factory=dict)
    node_rejected: dict[str, dict[str, int]] = field(default_factory=dict)
    path: Path | None = None
    topics: dict[str, Any] = field(default_factory=dict)

    @property
    def frames_present(self) -> int:
        """T, the number of frames the arrays hold."""
        return int(self.n_views.shape[0])

    @property
    def cut_short(self) -> bool:
        """Partial, or from a bag that was not closed (reports flag it)."""
        return self.partial or not self.complete
