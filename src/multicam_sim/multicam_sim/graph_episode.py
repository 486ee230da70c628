"""One episode of the graph's sim node: which frame comes next, from what, and when (no rclpy).

The node (:mod:`multicam_sim.nodes.sim_node`) turns messages into calls of a
:class:`GraphEpisode` and publishes the frames it returns; the clock is the caller's
(``now_s``, monotonic seconds), as the magnet driver's state machine's is.

Frame 0 waits, in lockstep, until every driver has announced ``ready`` (its status).

- **lockstep**: frame t + 1 is computed (``Simulation.step_to``) once all three drivers
  have published their position stamped t + 1 (:meth:`GraphEpisode.add_position` returns
  it); nothing is ever dropped, so a run equals the in-process episode.
- **realtime**: each tick of the node's timer at ``fps`` steps to the newest position of
  each camera (:meth:`GraphEpisode.tick`); a camera whose newest position is older than
  the frame counts as late, a tick the timer could not make as missed
  (:class:`~multicam_sim.timing.RealtimeSchedule`). Neither blocks. Every frame's held
  cameras go out with it (:mod:`multicam_sim.health`).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.sync import FrameAssembler
from multicam_common.units import MM_PER_M
from multicam_sim.config import SceneConfig
from multicam_sim.health import FrameHealth
from multicam_sim.simulation import Frame, Simulation
from multicam_sim.timing import RealtimeSchedule


class GraphEpisode:
    """The sim's side of one episode (module docstring).

    Args:
        config: the scene.
        mode: ``lockstep`` or ``realtime``.
        seed: the surgical sequence.
        frames: frames in the episode (0: realtime, until stopped).
        algorithm: the policy's algorithm (``jerk`` adds the motion penalty).
        camera_ids: the cameras (1, 2, 3).

    Raises:
        ParameterError: ``frames`` 0 outside realtime.
    """

    def __init__(
        self,
        config: SceneConfig,
        mode: str,
        seed: int,
        frames: int,
        algorithm: str,
        camera_ids: Iterable[int] = (1, 2, 3),
    ) -> None:
        if frames == 0 and mode != "realtime":
            raise ParameterError("parameter frames=0 (run until stopped) needs mode realtime")
        self.config, self.seed, self.frames = config, seed, frames
        self.algorithm, self.mode = algorithm, mode
        self.camera_ids = tuple(camera_ids)
        self.simulation = Simulation(config, seed, motion_penalty=algorithm == "jerk")
        self.positions = FrameAssembler(self.camera_ids)
        self.health = FrameHealth(self.camera_ids)  # held cameras, late, round trip
        self.schedule = RealtimeSchedule(config.fps)
        self.position_limit_m = 2.0 * max(config.workspace_x_mm, config.workspace_y_mm) / MM_PER_M
        self.held: dict[str, float] = {}  # the health of the newest frame
        self.drivers_ready = dict.fromkeys(self.camera_ids, False)
        self.running = False  # frame 0 is out
        self.started_at_s = self.published_at_s = self.waiting_since_s = 0.0
        self.started_at_unix_s = 0.0

    def info(self) -> dict:
        """What episode/info announces."""
        return {
            "algorithm": self.algorithm,
            "seed": self.seed,
            "frames": self.frames,
            "fps": self.config.fps,
            "mode": self.mode,
            "config": self.config.to_dict(),
        }

    def driver_status(self, camera_id: int, values: dict[str, str]) -> str:
        """Camera ``camera_id``'s driver's status ``values`` (``ready``, ``state``, ...);
        returns its fault ('' if none: a fault ends the run)."""
        self.drivers_ready[camera_id] = values.get("ready") == "true"
        self.health.driver_state(camera_id, values.get("state", "running"))
        return values.get("fault", "")

    def drivers_not_ready(self) -> list[str]:
        """Lockstep: the drivers frame 0 still waits for (realtime waits for none)."""
        if self.mode != "lockstep":
            return []
        return [
            f"magnet driver {i} (not ready on {topics.magnet_status(i)})"
            for i, ready in self.drivers_ready.items()
            if not ready
        ]

    def start(self, now_s: float, unix_s: float) -> Frame:
        """Frame 0 (the realtime schedule starts now; ``unix_s``: the wall clock)."""
        frame = self.simulation.reset()
        self.started_at_s = self.waiting_since_s = now_s
        self.started_at_unix_s = unix_s
        self.schedule.start(now_s)
        self.running = True
        return frame

    @property
    def over(self) -> bool:
        """The episode's last frame is out (never, with frames = 0)."""
        frame = self.simulation.frame
        return self.frames > 0 and frame is not None and frame.index >= self.frames - 1

    def published(self, now_s: float) -> None:
        """The newest frame went out at ``now_s`` (the round trip runs from here)."""
        self.published_at_s = now_s

    def add_position(
        self, camera_id: int, frame: int, position_m: np.ndarray, now_s: float
    ) -> Frame | None:
        """Camera ``camera_id``'s driver is at ``position_m`` (2,) for ``frame``.

        Returns:
            lockstep: frame t + 1 once all three positions of it are in; else None.
        """
        if 0 < self.frames <= frame:
            return None  # the answer to the last frame: no frame follows it
        complete = self.positions.add(frame, camera_id, position_m)
        current = self.simulation.frame if self.running else None
        if not complete or current is None or self.over or frame != current.index + 1:
            return None  # (after the last frame the drivers' answers are not needed)
        self.health.round_trips.add(now_s - self.published_at_s)
        if self.mode != "lockstep":
            return None
        positions_m = [complete[i] for i in self.camera_ids]
        return self._step(positions_m, dict.fromkeys(complete, frame), now_s)

    def tick(self, now_s: float) -> Frame | None:
        """Realtime: the next frame, at the newest position of each camera (None: over)."""
        current = self.simulation.frame
        if not self.running or current is None or self.over:
            return None
        self.schedule.tick(current.index + 1, now_s)
        newest = [self.positions.latest.get(i) for i in self.camera_ids]
        wall_mm = current.camera_wall_mm
        positions_m = [
            wall_mm[k] / MM_PER_M if item is None else item[1] for k, item in enumerate(newest)
        ]
        return self._step(
            positions_m, {i: self.positions.latest_frame(i) for i in self.camera_ids}, now_s
        )

    def _step(self, positions_m: list, position_frames: dict[int, int], now_s: float) -> Frame:
        """Frame t + 1 at ``positions_m``; ``position_frames``: the frame each position is for."""
        positions_mm = np.asarray(positions_m, dtype=np.float64) * MM_PER_M
        self.waiting_since_s = now_s
        frame = self.simulation.step_to(positions_mm)
        self.held = self.health.frame(frame.index, position_frames)
        return frame

    def overdue(self, now_s: float, timeout_s: float) -> str | None:
        """Lockstep: why the run must fail, if no frame came within ``timeout_s``."""
        current = self.simulation.frame if self.running else None
        if self.mode != "lockstep" or current is None or self.over:
            return None
        waited = now_s - self.waiting_since_s
        if waited <= timeout_s:
            return None
        missing = sorted(self.positions.missing(current.index + 1))
        return (
            f"lockstep: no position for frame {current.index + 1} from cameras {missing} "
            f"after {waited:.1f} s"
        )

    def statistics(self, now_s: float, unix_s: float) -> dict:
        """The run's statistics (``sim_stats.json``) at its end, ``now_s`` (``unix_s``)."""
        return {
            "frames": self.frames,
            "mode": self.mode,
            "wall_time_s": now_s - self.started_at_s,
            "started_at_unix_s": self.started_at_unix_s,  # frame 0 published
            "finished_at_unix_s": unix_s,  # the last frame published
            "dropped_position_frames": self.positions.dropped_frames,
            "missed_ticks": self.schedule.missed_ticks,
            **self.health.statistics(),  # late positions, held frames, round trip
        }
