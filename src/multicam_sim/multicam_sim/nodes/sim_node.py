"""sim_node: the surgical scene as a ROS node (docs/ros_graph.md).

Publishes, per frame t, stamped with sim time t / fps: tissue/points, state/image,
cameras/poses, tool/pose, reward and /clock; episode/info once (latched) and
episode/done after the last frame. Subscribes to camera_i/magnet/position.

- **lockstep**: frame t + 1 is computed (``Simulation.step_to``) once all three drivers
  have published their position stamped t + 1; nothing is ever dropped, so a run equals
  the in-process episode. No answer within ``step_timeout_s`` fails the run.
- **realtime**: a timer at ``fps`` steps to the newest position of each camera; a camera
  whose newest position is older than the frame counts as late, and every 1 / fps tick
  the sim could not make (the wall clock a whole period ahead of the frame) as missed.
  Neither blocks. Every frame's held cameras (late, or their driver in a fault, e-stop or
  watchdog) go out on ``health`` (:mod:`multicam_sim.health`).

With ``study:=true`` (a study graph, :mod:`multicam_common.ros.study`; lockstep only) the
episode's ``seed``, ``frames``, ``algorithm``, ``wait_for_subscribers`` and ``stats_path``
come from each episode the study controller sends instead, and the node runs one episode
after another: a fresh ``Simulation`` for each, ``ready`` once it is prepared, ``done``
once the last frame is out and the statistics are written.

Before frame 0 the node waits (up to ``start_timeout_s``) until the subscribers named in
``wait_for_subscribers`` (``"<topic>=<count>"``) have matched and, in lockstep, every
driver has announced ``ready`` on ``camera_i/magnet/status`` (the start handshake). A
driver that reports a fault there (its actuation stack went silent, ...) ends the run in
either mode with the driver's message. A malformed, wrong-frame or non-finite position is
a counted rejection (``InputGuard``), not a crash.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Bool, String

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.files import write_json_file
from multicam_common.names import ALGORITHMS
from multicam_common.ros import convert
from multicam_common.ros.input_guard import InputGuard, check_finite, check_frame_id
from multicam_common.ros.params import declare, declare_shared, install_choice_check
from multicam_common.ros.qos import message_type, topic_qos
from multicam_common.ros.runtime import NodeFailure, run_node
from multicam_common.ros.study import DONE, READY, StudyFollower, declare_study
from multicam_common.sync import FrameAssembler
from multicam_common.units import MM_PER_M
from multicam_sim.config import scene_config_file
from multicam_sim.health import FrameHealth
from multicam_sim.nodes.sim_messages import frame_messages, parse_wait_for
from multicam_sim.simulation import Frame, Simulation


class SimNode(Node):
    """The simulation shell: parameters, publishers, lockstep / realtime timing."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("sim_node", namespace=topics.NAMESPACE, **node_options)
        shared = declare_shared(self, "seed", "frames", "mode", "config_file")
        self.seed, self.frames, self.mode, config_file = shared
        algorithm = declare(
            self,
            "algorithm",
            "static",
            "algorithm (metadata; jerk adds gamma)",
            choices=ALGORITHMS,
            read_only=True,
        )
        wait_for = declare(
            self, "wait_for_subscribers", [""], "'<topic>=<count>' before frame 0", read_only=True
        )
        declare(
            self,
            "start_timeout_s",
            30.0,
            "wait for the graph at most this long",
            float_range=(0.1, 3600.0),
        )
        declare(
            self,
            "step_timeout_s",
            10.0,
            "lockstep: wait for the drivers at most this long",
            float_range=(0.01, 3600.0),
        )
        stats_path = declare(
            self, "stats_path", "", "write run statistics JSON here", read_only=True
        )
        install_choice_check(self, {"algorithm": ALGORITHMS})
        # Any length: past config.frames the scene goes on (multicam_sim.scene).
        self.config = scene_config_file(config_file)
        self.fps = self.config.fps
        study = declare_study(self)
        if study and self.mode != "lockstep":
            raise ParameterError("parameter study=true (a study graph) needs mode lockstep")
        self.finished = Future()
        self.begin_episode(self.seed, self.frames, algorithm, wait_for, stats_path)
        self.outputs = {
            t: self.create_publisher(message_type(t), t, topic_qos(t, self.mode))
            for t in (*topics.OBSERVATION_TOPICS, topics.EPISODE_DONE, topics.EPISODE_INFO)
        }
        self.guard = InputGuard(self)
        self.position_subscriptions = [
            self.create_subscription(
                convert.PointStamped,
                topics.magnet_position(i),
                self.guard.wrap(topics.magnet_position(i), lambda m, i=i: self.on_position(i, m)),
                topic_qos(topics.magnet_position(i), self.mode),
            )
            for i in topics.CAMERA_IDS
        ]
        self.drivers_ready: dict[int, bool] = dict.fromkeys(topics.CAMERA_IDS, False)
        self.status_subscriptions = [
            self.create_subscription(
                DiagnosticStatus,
                topics.magnet_status(i),
                self.guard.wrap(topics.magnet_status(i), lambda m, i=i: self.on_status(i, m)),
                topic_qos(topics.magnet_status(i)),
            )
            for i in topics.CAMERA_IDS
        ]
        self.watchdog = self.create_timer(0.25, self.check_progress)
        # Realtime: one timer at fps from the start, which also publishes frame 0, so that
        # frame k goes out k periods after it. (A timer created in a callback first fired
        # 2-3 periods late under the EventsExecutor: one missed tick per run.)
        realtime = self.mode == "realtime"
        self.start_timer = None
        self.tick_timer = self.create_timer(1.0 / self.fps, self.on_tick) if realtime else None
        self.study = StudyFollower(self, prepare=self.prepare, start=self.start) if study else None
        if self.study is None:
            self.start()

    def begin_episode(
        self, seed: int, frames: int, algorithm: str, wait_for: list[str], stats_path: str
    ) -> None:
        """The state of one episode: its settings and a fresh ``Simulation``."""
        if frames == 0 and self.mode != "realtime":
            raise ParameterError("parameter frames=0 (run until stopped) needs mode realtime")
        self.seed, self.frames, self.algorithm = seed, frames, algorithm
        self.stats_path = stats_path
        self.wait_for = parse_wait_for([entry for entry in wait_for if entry])
        self.simulation = Simulation(self.config, seed, motion_penalty=algorithm == "jerk")
        # First-call costs (kernels, a step, the packing) are paid while DDS discovery runs,
        # not after the graph is ready. try_start resets again; reset() is a fresh start.
        frame_messages(self.simulation.warm_up(), self.fps)
        self.positions = FrameAssembler(topics.CAMERA_IDS)
        self.health = FrameHealth(topics.CAMERA_IDS)  # held cameras, late, missed, round trip
        self.published_at = 0.0
        self.started_at = 0.0
        self.started_at_unix_s = 0.0
        self.running = False  # frame 0 is out
        self.waiting_since = time.monotonic()

    def prepare(self, spec: dict[str, Any]) -> None:
        """A study graph's next episode (:mod:`multicam_common.ros.study`)."""
        self.begin_episode(
            spec["seed"],
            spec["frames"],
            spec["algorithm"],
            spec["wait_for_subscribers"],
            spec["stats_path"],
        )
        self.study.report(READY)

    def start(self, spec: dict[str, Any] | None = None) -> None:
        """Announce the episode (episode/info) and, in lockstep, wait for the graph."""
        info = {
            "algorithm": self.algorithm,
            "seed": self.seed,
            "frames": self.frames,
            "fps": self.fps,
            "mode": self.mode,
            "config": self.config.to_dict(),
        }
        self.outputs[topics.EPISODE_INFO].publish(String(data=json.dumps(info)))
        self.waiting_since = time.monotonic()
        if self.mode == "lockstep":
            if self.start_timer is not None:  # the last episode's (cancelled)
                self.destroy_timer(self.start_timer)
            self.start_timer = self.create_timer(0.05, self.try_start)

    # --- start-up -------------------------------------------------------------------------
    def missing_readers(self) -> list[str]:
        missing = [
            f"{topic} ({self.outputs[topic].get_subscription_count()}/{count} subscribers)"
            for topic, count in self.wait_for.items()
            if self.outputs[topic].get_subscription_count() < count
        ]
        if self.mode == "lockstep":
            missing += [
                f"magnet driver {i} (not ready on {topics.magnet_status(i)})"
                for i, ready in self.drivers_ready.items()
                if not ready
            ]
        return missing

    def try_start(self) -> None:
        missing = self.missing_readers()
        if missing:
            if time.monotonic() - self.waiting_since > self.get_parameter("start_timeout_s").value:
                self.fail("graph not ready: waiting for " + ", ".join(missing))
            return
        if self.start_timer is not None:
            self.start_timer.cancel()
        waited = time.monotonic() - self.waiting_since
        self.started_at_unix_s = time.time()
        self.publish(self.simulation.reset())
        self.started_at = time.monotonic()  # realtime: frame k is due k / fps after this
        self.running = True
        self.get_logger().info(f"frame 0 published ({waited:.2f} s waiting for the graph)")

    def on_status(self, camera_id: int, message: DiagnosticStatus) -> None:
        values = {entry.key: entry.value for entry in message.values}
        self.drivers_ready[camera_id] = values.get("ready") == "true"
        self.health.driver_state(camera_id, values.get("state", "running"))
        if values.get("fault"):
            self.fail(f"magnet driver {camera_id}: {message.message}")

    # --- stepping -------------------------------------------------------------------------
    def on_position(self, camera_id: int, message: convert.PointStamped) -> None:
        check_frame_id(message, topics.WALL_FRAME)
        limit_m = 2.0 * max(self.config.workspace_x_mm, self.config.workspace_y_mm) / MM_PER_M
        position_m = check_finite(convert.point_from_message(message)[:2], "position", limit_m)
        frame = convert.frame_from_stamp(message.header.stamp, self.fps)
        if 0 < self.frames <= frame:
            return  # the answer to the last frame: no frame follows it
        complete = self.positions.add(frame, camera_id, position_m)
        current = self.simulation.frame if self.running else None
        if not complete or current is None or self.episode_over or frame != current.index + 1:
            return  # (after the last frame the drivers' answers are not needed)
        self.health.round_trips.add(time.perf_counter() - self.published_at)
        if self.mode == "lockstep":
            self.step([complete[i] for i in topics.CAMERA_IDS], dict.fromkeys(complete, frame))

    def on_tick(self) -> None:
        if not self.running:
            self.try_start()
            return
        current = self.simulation.frame
        if current is None or self.episode_over:
            return
        target = current.index + 1
        # Whole periods the wall clock is ahead of this frame's slot: each is a tick the
        # timer could not make (a callback overran), so a frame that missed its slot.
        behind = int((time.monotonic() - self.started_at) * self.fps) - target
        self.health.missed_ticks = max(self.health.missed_ticks, behind)
        wall_mm = current.camera_wall_mm
        newest = [self.positions.latest.get(i) for i in topics.CAMERA_IDS]
        self.step(
            [wall_mm[k] / MM_PER_M if item is None else item[1] for k, item in enumerate(newest)],
            {i: self.positions.latest_frame(i) for i in topics.CAMERA_IDS},
        )

    def step(self, positions_m: list[np.ndarray], position_frames: dict[int, int]) -> None:
        """Frame t + 1 at ``positions_m``; ``position_frames``: the frame each position is for."""
        positions_mm = np.asarray(positions_m, dtype=np.float64) * MM_PER_M
        self.waiting_since = time.monotonic()
        frame = self.simulation.step_to(positions_mm)
        self.publish(frame, self.health.frame(frame.index, position_frames))

    @property
    def episode_over(self) -> bool:
        """The run's last frame has been published (never, with frames = 0)."""
        frame = self.simulation.frame
        return self.frames > 0 and frame is not None and frame.index >= self.frames - 1

    def check_progress(self) -> None:
        current = self.simulation.frame if self.running else None
        if self.mode != "lockstep" or current is None or self.finished.done() or self.episode_over:
            return
        waited = time.monotonic() - self.waiting_since
        if waited > self.get_parameter("step_timeout_s").value:
            missing = sorted(self.positions.missing(current.index + 1))
            self.fail(
                f"lockstep: no position for frame {current.index + 1} from cameras {missing} "
                f"after {waited:.1f} s"
            )

    # --- publishing -----------------------------------------------------------------------
    def publish(self, frame: Frame, held: dict[str, float] | None = None) -> None:
        self.published_at = time.perf_counter()
        for topic, message in frame_messages(frame, self.fps, held).items():
            self.outputs[topic].publish(message)
        if self.episode_over:
            self.finish()
        elif self.mode == "lockstep":
            self.simulation.prefetch()  # while the policy and the drivers answer

    def finish(self) -> None:
        if self.tick_timer is not None:
            self.tick_timer.cancel()
        self.outputs[topics.EPISODE_DONE].publish(Bool(data=True))
        stats = {
            "frames": self.frames,
            "mode": self.mode,
            "wall_time_s": time.monotonic() - self.started_at,
            "started_at_unix_s": self.started_at_unix_s,  # frame 0 published
            "finished_at_unix_s": time.time(),  # the last frame published
            "dropped_position_frames": self.positions.dropped_frames,
            **self.health.statistics(),  # late positions, missed ticks, held frames, round trip
        }
        self.get_logger().info(f"episode done: {json.dumps(stats)}")
        if self.stats_path and (problem := write_json_file(self.stats_path, stats)):
            return self.fail(problem)
        if self.study is not None:
            self.study.report(DONE)
        else:
            self.finished.set_result(stats)

    def fail(self, reason: str) -> None:
        if not self.finished.done():
            self.finished.set_exception(NodeFailure(reason))


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_sim sim_node``."""
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
