"""Which cameras held on each rendered frame, and why: the run's own health (no rclpy).

Realtime steps to whatever positions have arrived (docs/ros_graph.md). A camera none of
whose driver's positions came in since the last frame is rendered where it was: it *held*
on that frame (one whose answers come a frame late still moves every frame: it is late,
not held). :class:`FrameHealth` names the reason from what the sim knows, the driver's
last state on ``camera_i/magnet/status``:

==========  ===================================================================
reason      the camera held on the frame because
==========  ===================================================================
fault       its driver is in a fault (it answers nothing until measured again)
estop       the e-stop is engaged (its driver answers, holding)
watchdog    its driver got no command for ``watchdog_s`` (a stalled policy)
late        no new position came (realtime jitter, or a stall the driver cannot
            report: the driver itself paused)
==========  ===================================================================

Each frame's held cameras are published on ``/multicam/health`` (``camera<i>_<reason>``
= 1); the offline summary (``multicam_metrics.health``) counts them and flags the run.
The class also keeps the per-camera statistics the sim writes to ``sim_stats.json``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping

from multicam_sim.timing import LatencyHistogram

HELD_REASONS = ("fault", "estop", "watchdog", "late")
DRIVER_HOLD_STATES = ("fault", "estop", "watchdog")  # driver states that explain a hold


def held_name(camera_id: int, reason: str) -> str:
    """The health message's name for camera ``camera_id`` held for ``reason``."""
    return f"camera{camera_id}_{reason}"


def parse_held_name(name: str) -> tuple[int, str] | None:
    """``"camera2_watchdog"`` -> ``(2, "watchdog")``; None for any other name."""
    camera, _, reason = name.partition("_")
    if not camera.startswith("camera") or not camera[6:].isdigit() or reason not in HELD_REASONS:
        return None
    return int(camera[6:]), reason


class FrameHealth:
    """Per-frame held cameras and the run statistics of the sim.

    Args:
        camera_ids: the cameras (1, 2, 3).
    """

    def __init__(self, camera_ids: Iterable[int]) -> None:
        self.states = dict.fromkeys(camera_ids, "running")
        self.late_positions = dict.fromkeys(self.states, 0)
        self._rendered = dict.fromkeys(self.states, 0)  # frame of the position last rendered
        self.held_frames: Counter = Counter()  # reason -> frames on which any camera held
        self.round_trips = LatencyHistogram()  # frame t published -> all positions of t + 1

    def driver_state(self, camera_id: int, state: str) -> None:
        """Camera ``camera_id``'s driver announced ``state`` (``running``, ``watchdog``, ...)."""
        self.states[camera_id] = state

    def frame(self, index: int, newest: Mapping[int, int]) -> dict[str, float]:
        """The health of frame ``index``, about to be published.

        Args:
            index: the frame.
            newest: camera -> the frame of its newest position (-1: none yet); a camera
                whose newest is older than ``index`` counts as a late position.

        Returns:
            ``{camera<i>_<reason>: 1.0}`` for each camera that held ({} if none did).
        """
        held = {}
        for camera_id, state in self.states.items():
            position_frame = newest.get(camera_id, -1)
            self.late_positions[camera_id] += int(position_frame < index)
            if position_frame <= self._rendered[camera_id]:  # nothing new: rendered where it was
                held[camera_id] = state if state in DRIVER_HOLD_STATES else "late"
            elif state == "estop":
                held[camera_id] = "estop"  # answered, holding
            self._rendered[camera_id] = max(self._rendered[camera_id], position_frame)
        for reason in set(held.values()):
            self.held_frames[reason] += 1
        return {held_name(camera_id, reason): 1.0 for camera_id, reason in held.items()}

    def statistics(self) -> dict:
        """Late positions per camera, held frames by reason, round trip."""
        return {
            "late_positions": {f"camera_{i}": n for i, n in self.late_positions.items()},
            "held_frames": {reason: self.held_frames[reason] for reason in HELD_REASONS},
            "round_trip_ms": self.round_trips.summary(),
        }
