"""sim_node: the surgical scene as a ROS node (docs/ros_graph.md).

Publishes, per frame t, stamped with sim time t / fps: tissue/points, state/image,
cameras/poses, tool/pose, reward and /clock; episode/info once (latched) and
episode/done after the last frame. Subscribes to camera_i/magnet/position.

- **lockstep**: frame t + 1 is computed (``Simulation.step_to``) once all three drivers
  have published their position stamped t + 1; nothing is ever dropped, so a run equals
  the in-process episode. No answer within ``step_timeout_s`` fails the run.
- **realtime**: a timer at ``fps`` steps to the newest position of each camera; a camera
  whose newest position is older than the frame counts as late, a frame published more
  than one period after its wall-clock slot counts as overrun. Neither blocks.

Before frame 0 the node waits (up to ``start_timeout_s``) until the subscribers named in
``wait_for_subscribers`` (``"<topic>=<count>"``) have matched and, in lockstep, every
driver's position publisher is there.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import yaml
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, String

from multicam_sim import topics
from multicam_sim.config import SceneConfig
from multicam_sim.nodes import convert
from multicam_sim.nodes.params import ParameterError, declare, install_choice_check
from multicam_sim.nodes.qos import MODES, topic_qos
from multicam_sim.nodes.runtime import NodeFailure, run_node
from multicam_sim.nodes.sync import FrameAssembler
from multicam_sim.reward import REWARD_TERMS
from multicam_sim.simulation import Frame, Simulation

ALGORITHMS = ("static", "random", "q3d", "c1", "c2", "c3", "jerk")
OBSERVATION_TOPICS = (
    topics.TISSUE_POINTS, topics.STATE_IMAGE, topics.CAMERA_POSES, topics.TOOL_POSE,
    topics.REWARD, topics.CLOCK,
)


def load_config(path: str, frames: int) -> SceneConfig:
    """The scene config from a YAML file of overrides ('' = defaults), with ``frames`` set."""
    overrides = yaml.safe_load(Path(path).read_text()) if path else {}
    return SceneConfig.from_dict({**(overrides or {}), "frames": frames})


def parse_wait_for(entries: list[str]) -> dict[str, int]:
    """``["state/image=2", "/clock=1"]`` -> ``{"/multicam/state/image": 2, "/clock": 1}``."""
    wanted = {}
    for entry in entries:
        name, _, count = entry.partition("=")
        topic = name if name.startswith("/") else f"{topics.NAMESPACE}/{name}"
        if topic not in OBSERVATION_TOPICS or not count.isdigit():
            raise ParameterError(f"wait_for_subscribers entry {entry!r} must be '<sim topic>=<count>'")
        wanted[topic] = int(count)
    return wanted


class SimNode(Node):
    """The simulation shell: parameters, publishers, lockstep / realtime timing."""

    def __init__(self) -> None:
        super().__init__("sim_node", namespace=topics.NAMESPACE)
        self.seed = declare(self, "seed", 1000, "surgical sequence (1000 = the test sequence)",
                            integer_range=(0, 2**31 - 1), read_only=True)
        self.frames = declare(self, "frames", 1000, "frames in the episode",
                              integer_range=(1, 10_000_000), read_only=True)
        self.mode = declare(self, "mode", "lockstep", "lockstep or realtime", choices=MODES, read_only=True)
        algorithm = declare(self, "algorithm", "static", "algorithm (metadata; jerk adds gamma)",
                            choices=ALGORITHMS, read_only=True)
        config_file = declare(self, "config_file", "", "YAML of SceneConfig overrides", read_only=True)
        wait_for = declare(self, "wait_for_subscribers", [""], "'<topic>=<count>' before frame 0",
                           read_only=True)
        declare(self, "start_timeout_s", 30.0, "wait for the graph at most this long",
                float_range=(0.1, 3600.0))
        declare(self, "step_timeout_s", 10.0, "lockstep: wait for the drivers at most this long",
                float_range=(0.01, 3600.0))
        self.stats_path = declare(self, "stats_path", "", "write run statistics JSON here", read_only=True)
        install_choice_check(self, {"mode": MODES, "algorithm": ALGORITHMS})
        self.wait_for = parse_wait_for([entry for entry in wait_for if entry])
        self.config = load_config(config_file, self.frames)
        self.fps = self.config.fps
        self.simulation = Simulation(self.config, self.seed, motion_penalty=algorithm == "jerk")
        self.finished = Future()
        self.positions = FrameAssembler(topics.CAMERA_IDS)
        self.late_positions = dict.fromkeys(topics.CAMERA_IDS, 0)
        self.overruns = 0
        self.started_at = 0.0
        self.waiting_since = time.monotonic()
        self.outputs = {t: self.create_publisher(_TYPES[t], t, topic_qos(t, self.mode))
                            for t in (*OBSERVATION_TOPICS, topics.EPISODE_DONE, topics.EPISODE_INFO)}
        self.position_subscriptions = [
            self.create_subscription(
                convert.PointStamped, topics.magnet_position(i),
                lambda message, camera_id=i: self.on_position(camera_id, message),
                topic_qos(topics.magnet_position(i), self.mode))
            for i in topics.CAMERA_IDS
        ]
        info = {"algorithm": algorithm, "seed": self.seed, "frames": self.frames, "fps": self.fps,
                "mode": self.mode, "config": self.config.to_dict()}
        self.outputs[topics.EPISODE_INFO].publish(String(data=json.dumps(info)))
        self.start_timer = self.create_timer(0.05, self.try_start)
        self.watchdog = self.create_timer(0.25, self.check_progress)
        self.tick_timer = None

    # --- start-up -------------------------------------------------------------------------
    def missing_readers(self) -> list[str]:
        missing = [f"{topic} ({self.outputs[topic].get_subscription_count()}/{count} subscribers)"
                   for topic, count in self.wait_for.items()
                   if self.outputs[topic].get_subscription_count() < count]
        if self.mode == "lockstep":
            missing += [f"{s.topic_name} (no driver)" for s in self.position_subscriptions
                        if s.get_publisher_count() < 1]
        return missing

    def try_start(self) -> None:
        missing = self.missing_readers()
        if missing:
            if time.monotonic() - self.waiting_since > self.get_parameter("start_timeout_s").value:
                self.fail("graph not ready: waiting for " + ", ".join(missing))
            return
        self.start_timer.cancel()
        self.publish(self.simulation.reset())
        self.started_at = time.monotonic()  # realtime: frame k is due k / fps after this
        if self.mode == "realtime":
            self.tick_timer = self.create_timer(1.0 / self.fps, self.on_tick)

    # --- stepping -------------------------------------------------------------------------
    def on_position(self, camera_id: int, message: convert.PointStamped) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, self.fps)
        complete = self.positions.add(frame, camera_id, convert.point_from_message(message)[:2])
        current = self.simulation.frame
        if self.simulation.done:
            return  # the drivers' answer to the last frame: the episode is over
        if self.mode == "lockstep" and complete and current is not None and frame == current.index + 1:
            self.step([complete[i] for i in topics.CAMERA_IDS])

    def on_tick(self) -> None:
        current = self.simulation.frame
        if current is None or self.simulation.done:
            return
        target = current.index + 1
        for i in topics.CAMERA_IDS:
            if self.positions.latest_frame(i) < target:
                self.late_positions[i] += 1
        slot = self.started_at + target / self.fps
        if time.monotonic() > slot + 1.0 / self.fps:
            self.overruns += 1
        wall_mm = current.camera_wall_mm
        newest = [self.positions.latest.get(i) for i in topics.CAMERA_IDS]
        self.step([wall_mm[k] / 1000.0 if item is None else item[1] for k, item in enumerate(newest)])

    def step(self, positions_m: list[np.ndarray]) -> None:
        positions_mm = np.asarray(positions_m, dtype=np.float64) * 1000.0
        self.waiting_since = time.monotonic()
        self.publish(self.simulation.step_to(positions_mm))

    def check_progress(self) -> None:
        current = self.simulation.frame
        if self.mode != "lockstep" or current is None or self.finished.done():
            return
        waited = time.monotonic() - self.waiting_since
        if waited > self.get_parameter("step_timeout_s").value:
            missing = sorted(self.positions.missing(current.index + 1))
            self.fail(f"lockstep: no position for frame {current.index + 1} from cameras {missing} "
                      f"after {waited:.1f} s")

    # --- publishing -----------------------------------------------------------------------
    def publish(self, frame: Frame) -> None:
        for topic, message in frame_messages(frame, self.fps).items():
            self.outputs[topic].publish(message)
        if self.simulation.done:
            self.finish()

    def finish(self) -> None:
        if self.tick_timer is not None:
            self.tick_timer.cancel()
        self.outputs[topics.EPISODE_DONE].publish(Bool(data=True))
        for publisher in self.outputs.values():  # a reliable reader must have it all
            publisher.wait_for_all_acked(Duration(seconds=5.0))  # before this process exits
        stats = {"frames": self.frames, "mode": self.mode,
                 "wall_time_s": time.monotonic() - self.started_at,
                 "late_positions": {f"camera_{i}": n for i, n in self.late_positions.items()},
                 "overruns": self.overruns, "dropped_position_frames": self.positions.dropped_frames}
        self.get_logger().info(f"episode done: {json.dumps(stats)}")
        if self.stats_path:
            Path(self.stats_path).write_text(json.dumps(stats, indent=2) + "\n")
        self.finished.set_result(stats)

    def fail(self, reason: str) -> None:
        if not self.finished.done():
            self.finished.set_exception(NodeFailure(reason))


def frame_messages(frame: Frame, fps: float) -> dict[str, object]:
    """The observation messages of one frame, by topic (SI units, REP 103)."""
    world = convert.header(frame.index, fps, topics.WORLD_FRAME)
    shaft = frame.tool_tip_mm - frame.tool_pivot_mm
    reward = dict(zip(REWARD_TERMS, frame.reward.as_array(), strict=True))
    cloud = convert.tissue_cloud(frame.tissue_points_mm, frame.n_views, frame.state)
    return {
        topics.TISSUE_POINTS: convert.cloud_to_message(cloud, world),
        topics.STATE_IMAGE: convert.image_to_message(frame.state, world),
        topics.CAMERA_POSES: convert.poses_to_message(frame.camera_position_mm / 1000.0,
                                                      frame.camera_axis, world),
        topics.TOOL_POSE: convert.pose_to_message(frame.tool_tip_mm / 1000.0, shaft, world),
        topics.REWARD: convert.named_values_to_message(reward, world),
        topics.CLOCK: Clock(clock=world.stamp),
    }


_TYPES = {
    topics.TISSUE_POINTS: convert.PointCloud2, topics.STATE_IMAGE: convert.Image,
    topics.CAMERA_POSES: convert.PoseArray, topics.TOOL_POSE: convert.PoseStamped,
    topics.REWARD: convert.JointState, topics.CLOCK: Clock, topics.EPISODE_DONE: Bool,
    topics.EPISODE_INFO: String,
}


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_sim sim_node``."""
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
