"""The graph fault suite's helpers: a real ``multicam run`` whose nodes are paused or
joined by an intruder, and what its bag shows (docs/safety.md, "graph faults").

:func:`start_run` starts ``multicam run`` as its own process group (every node its own
process, DDS on localhost; :func:`helpers.processes.node_process_of` finds one of its
nodes); :func:`pause` SIGSTOPs it for a while. :func:`obedience` reads the bag back and
says, frame by frame, whether every camera did what the policy commanded (its recorded
``camera_i/cmd``, through the joint clamp of the positions it was rendered at), which is
how "the cameras obey the policy again" is measured; :class:`Intruder` is the foreign
publisher.
"""

from __future__ import annotations

import bisect
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import psutil

from multicam_common import topics
from multicam_common.ros import convert
from multicam_metrics.bags import BagReader
from multicam_sim.cameras import clamp_moves
from multicam_sim.config import SceneConfig

from helpers.commands import MULTICAM, multicam_run_argv
from helpers.driver_probe import node_env

CONFIG = SceneConfig()
FPS = CONFIG.fps


def start_run(out: Path, domain_id: int, **options: object) -> subprocess.Popen:
    """``multicam run --algorithm random [OPTIONS] --domain-id DOMAIN_ID --out OUT`` in its
    own session (``options`` as :func:`helpers.commands.multicam_run_argv` takes them);
    output in OUT.log."""
    command = [*MULTICAM, *multicam_run_argv(out, domain_id=domain_id, **options)]
    log = out.with_suffix(".log").open("w")
    return subprocess.Popen(
        command, env=node_env(domain_id), stdout=log, stderr=log, start_new_session=True
    )


def pause(process: psutil.Process, seconds: float) -> tuple[float, float]:
    """SIGSTOP ``process`` for ``seconds``; the wall times (time.time) of stop and resume."""
    stopped = time.time()
    process.send_signal(signal.SIGSTOP)
    time.sleep(seconds)
    process.send_signal(signal.SIGCONT)
    return stopped, time.time()


def finish(run: subprocess.Popen, timeout_s: float = 300.0) -> int:
    """Wait for the run; interrupt its process group if it does not end."""
    try:
        return run.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(run.pid, signal.SIGINT)
        return run.wait(timeout=120)


@dataclass
class Obedience:
    """What the cameras did, frame by frame (frames 0 .. T-1 of the bag)."""

    frames: np.ndarray  # (T,) frame indices with poses
    wall_mm: np.ndarray  # (T, 3, 2) rendered wall positions
    receive_s: np.ndarray  # (T,) when the recorder got each frame's poses (time.time)
    obeyed: np.ndarray  # (T - 1,) bool: every camera did frame t's command (clamped)
    commanded: np.ndarray  # (T - 1,) bool: frame t had all three commands
    driver_step_mm: float  # the largest per-axis step between two reports of a driver
    reported_mm: dict[int, dict[int, np.ndarray]]  # camera -> frame -> the driver's position

    def frame_at(self, wall_s: float) -> int:
        """The first frame the recorder received at or after ``wall_s``."""
        return int(self.frames[np.searchsorted(self.receive_s, wall_s)])

    def first_obeyed(self, from_frame: int) -> int | None:
        """The first frame >= ``from_frame`` on which every camera obeyed its command."""
        hits = np.nonzero(self.obeyed & (self.frames[:-1] >= from_frame))[0]
        return int(self.frames[hits[0]]) if len(hits) else None

    @property
    def max_rendered_step_mm(self) -> float:
        """The largest per-axis step of a rendered camera from one frame to the next."""
        return float(np.max(np.abs(np.diff(self.wall_mm, axis=0)))) if len(self.frames) > 1 else 0.0

    def render_sources(self) -> np.ndarray:
        """(T, 3) int: for each frame and camera, the newest driver report at or before the
        frame whose position is the rendered one (-1: the sim rendered a position its
        driver never reported).

        A realtime bag can lack a driver's first reports (its positions are keep-last 1, and
        the recorder may match a driver's writer after the driver has matched it): up to the
        driver's first report in the bag, a pose that matches none is the frame itself
        (the bag cannot say which report it was)."""
        sources = np.full((len(self.frames), len(topics.CAMERA_IDS)), -1)
        for c, camera in enumerate(topics.CAMERA_IDS):
            positions = self.reported_mm[camera]
            known = sorted(positions)
            for k, frame in enumerate(self.frames):
                earlier = known[: bisect.bisect_right(known, int(frame))]
                for f in reversed(earlier):
                    if np.all(np.abs(positions[f] - self.wall_mm[k, c]) < 1e-6):
                        sources[k, c] = f
                        break
                else:
                    if not known or frame <= known[0]:  # before the bag's first report
                        sources[k, c] = frame
        return sources

    def max_rendered_speed_mm(self, sources: np.ndarray) -> float:
        """The largest rendered per-axis step per frame of driver time between the two
        reports rendered (a late answer caught up spreads over the frames it was late)."""
        if len(self.frames) < 2:
            return 0.0
        steps = np.max(np.abs(np.diff(self.wall_mm, axis=0)), axis=2)  # (T - 1, 3)
        elapsed = np.maximum(np.diff(sources, axis=0), 1)
        return float(np.max(steps / elapsed))


def obedience(bag: Path) -> Obedience:
    """Read the bag's poses, commands and driver positions (:class:`Obedience`)."""
    poses: dict[int, tuple[np.ndarray, float]] = {}
    commands: dict[int, dict[int, np.ndarray]] = {}
    reported: dict[int, dict[int, np.ndarray]] = {i: {} for i in topics.CAMERA_IDS}
    cmd_topics = {topics.camera_cmd(i): i for i in topics.CAMERA_IDS}
    position_topics = {topics.magnet_position(i): i for i in topics.CAMERA_IDS}
    with BagReader(bag) as reader:
        wanted = [topics.CAMERA_POSES, *cmd_topics, *position_topics]
        for item in reader.messages([t for t in wanted if t in reader.topics]):
            message = item.message
            frame = convert.frame_from_stamp(message.header.stamp, FPS)
            if item.topic == topics.CAMERA_POSES:
                wall = [[p.position.x * 1e3, p.position.y * 1e3] for p in message.poses]
                poses.setdefault(frame, (np.round(np.array(wall), 6), item.log_time_ns / 1e9))
            elif item.topic in cmd_topics:
                step = np.array([message.vector.x, message.vector.y]) * 1e3
                commands.setdefault(frame, {})[cmd_topics[item.topic]] = np.round(step, 6)
            else:
                point = np.array([message.point.x, message.point.y]) * 1e3
                reported[position_topics[item.topic]][frame] = np.round(point, 6)
    frames = np.array(sorted(poses))
    wall_mm = np.array([poses[f][0] for f in frames])
    receive_s = np.maximum.accumulate(np.array([poses[f][1] for f in frames]))
    obeyed, commanded = [], []
    for k, frame in enumerate(frames[:-1]):
        steps = commands.get(int(frame), {})
        commanded.append(len(steps) == 3 and frames[k + 1] == frame + 1)
        if not commanded[-1]:
            obeyed.append(False)
            continue
        delta = np.array([steps[i] for i in topics.CAMERA_IDS])
        expected = clamp_moves(wall_mm[k], delta, CONFIG).positions_mm
        obeyed.append(bool(np.all(np.abs(expected - wall_mm[k + 1]) < 1e-6)))
    largest = 0.0
    for positions in reported.values():
        known = sorted(positions)
        for a, b in zip(known, known[1:], strict=False):
            largest = max(largest, float(np.max(np.abs(positions[b] - positions[a]))))
    return Obedience(
        frames, wall_mm, receive_s, np.array(obeyed), np.array(commanded), largest, reported
    )


class Intruder:
    """A foreign node on the graph's domain: for every frame the graph publishes (it
    follows ``/clock``) it publishes, stamped with that frame, a cloud with the wrong
    fields and a 50x50 image (malformed), and a well-formed zero cloud and image
    (copies that only the publisher check can tell from the sim's)."""

    def __init__(self, domain_id: int, mode: str = "lockstep") -> None:
        import threading

        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Image, PointCloud2, PointField

        from multicam_common.ros.qos import topic_qos

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("intruder", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.sent: dict[str, int] = {}
        self.cloud = self.node.create_publisher(
            PointCloud2, topics.TISSUE_POINTS, topic_qos(topics.TISSUE_POINTS, mode)
        )
        self.image = self.node.create_publisher(
            Image, topics.STATE_IMAGE, topic_qos(topics.STATE_IMAGE, mode)
        )
        fields = [
            PointField(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate("abc")
        ]
        self.bad_cloud = PointCloud2(
            height=1,
            width=2,
            fields=fields,
            point_step=12,
            row_step=24,
            data=bytes(24),
            is_dense=True,
        )
        self.bad_image = Image(height=50, width=50, encoding="rgb8", step=150, data=bytes(7500))
        rows, cols = CONFIG.grid_rows, CONFIG.grid_cols
        cloud = convert.tissue_cloud(
            np.zeros((rows, cols, 3)),
            np.zeros((rows, cols), np.uint8),
            np.zeros((rows, cols, 3), np.uint8),
        )
        self.copy_cloud = convert.cloud_to_message(
            cloud, convert.header(0, FPS, topics.WORLD_FRAME)
        )
        self.copy_image = convert.image_to_message(
            np.zeros((rows, cols, 3), np.uint8), convert.header(0, FPS, topics.WORLD_FRAME)
        )
        self.node.create_subscription(
            Clock, topics.CLOCK, self.on_clock, topic_qos(topics.CLOCK, mode)
        )
        self.running = True
        self.thread = threading.Thread(target=self.spin, daemon=True)
        self.thread.start()

    def spin(self) -> None:
        while self.running:
            self.executor.spin_once(timeout_sec=0.05)

    def on_clock(self, message) -> None:
        sends = (
            (self.cloud, self.bad_cloud),
            (self.image, self.bad_image),
            (self.cloud, self.copy_cloud),
            (self.image, self.copy_image),
        )
        for publisher, template in sends:
            template.header.stamp = message.clock
            template.header.frame_id = topics.WORLD_FRAME
            publisher.publish(template)
            self.sent[publisher.topic_name] = self.sent.get(publisher.topic_name, 0) + 1

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=10)
        self.executor.shutdown()
        self.node.destroy_node()
        import rclpy

        rclpy.shutdown(context=self.context)
