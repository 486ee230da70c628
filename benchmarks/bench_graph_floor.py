"""The lockstep graph's messaging floor in rclpy: the graph's topology with no work in it.

How fast can *any* rclpy graph of this shape run its lockstep loop on this machine? Seven
processes (or, with ``--compose``, the sim, policy and drivers in one) exchange the real
messages of a frame, built once by the real sim (the 460 kB cloud included), on the real
topics and QoS, with the launcher's Fast DDS profile, the nodes' executor and spin loop:

- *sim* publishes the frame's six messages, then waits for the three positions of the
  next frame (no scene, no step);
- *policy* answers the state image with three commands (no policy);
- each of three *drivers* reads the three commands and its two peers' positions and
  publishes its position once it has all three commands (no clamp, no backend);
- *metrics* reads the cloud and the poses and publishes one metrics message (no metric);
- *recorder* takes every topic serialised (``raw=True``) and counts it (no bag).

It prints the skeleton's lockstep frames/s next to the in-process episode's (measured in
the same run, as ``bench_graph.py`` does), and each process's CPU per frame. What the
real graph adds to this floor is its own work; the ratio skeleton / in-process bounds
from above what the real graph can reach with rclpy (docs/performance.md).

    .venv/bin/python benchmarks/bench_graph_floor.py [--frames 2000] [--compose both]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROLES = ("sim", "policy", "driver", "metrics", "recorder", "core")
SETTLE_S = 2.0  # after every reader of the sim has matched: the other pairs match too


def make_sim(node, frames: int, done) -> None:
    """The sim's publishing and waiting, on ``node`` (no scene step)."""
    from multicam_common import topics
    from multicam_common.ros import convert
    from multicam_common.ros.qos import message_type, topic_qos
    from multicam_sim.config import scene_config_file
    from multicam_sim.nodes.sim_messages import frame_messages
    from multicam_sim.simulation import Simulation

    config = scene_config_file("")
    fps = config.fps
    messages = frame_messages(Simulation(config, 1000).reset(), fps)
    writers = {
        t: node.create_publisher(message_type(t), t, topic_qos(t, "lockstep")) for t in messages
    }
    state = {"frame": -1, "answers": {}, "t0": 0.0, "started": False, "ready_at": None}

    def publish(frame: int) -> None:
        stamp = convert.stamp_from_frame(frame, fps)
        for topic, message in messages.items():
            if topic == topics.CLOCK:
                message.clock = stamp
            else:
                message.header.stamp = stamp
            writers[topic].publish(message)
        state["frame"] = frame

    def on_position(camera_id: int, message) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, fps)
        answers = state["answers"].setdefault(frame, set())
        answers.add(camera_id)
        if frame == state["frame"] + 1 and len(answers) == 3:
            del state["answers"][frame]
            if frame == 1:
                print("LOOP", flush=True)  # the parent reads every process's CPU now
                state["t0"] = time.perf_counter()  # frame 0's wake-ups excluded
            if frame >= frames:
                done["wall_s"] = time.perf_counter() - state["t0"]
                done["finished"] = True
                return
            publish(frame)

    for i in topics.CAMERA_IDS:
        t = topics.magnet_position(i)
        node.create_subscription(
            message_type(t), t, lambda m, i=i: on_position(i, m), topic_qos(t, "lockstep")
        )

    def try_start() -> None:
        if state["started"]:
            return
        cloud = writers[topics.TISSUE_POINTS].get_subscription_count()
        image = writers[topics.STATE_IMAGE].get_subscription_count()
        if cloud < 2 or image < 2:  # metrics + recorder; policy + recorder
            return
        if state["ready_at"] is None:
            state["ready_at"] = time.monotonic()
        if time.monotonic() - state["ready_at"] >= SETTLE_S:
            state["started"] = True
            publish(0)

    node.create_timer(0.05, try_start)


def make_policy(node) -> None:
    from multicam_common import topics
    from multicam_common.ros import convert
    from multicam_common.ros.qos import message_type, topic_qos

    writers = {
        i: node.create_publisher(
            message_type(topics.camera_cmd(i)),
            topics.camera_cmd(i),
            topic_qos(topics.camera_cmd(i), "lockstep"),
        )
        for i in topics.CAMERA_IDS
    }

    def on_image(message) -> None:
        header = message.header
        for writer in writers.values():
            writer.publish(convert.vector_to_message((0.0, 0.0, 0.0), header))

    t = topics.STATE_IMAGE
    node.create_subscription(message_type(t), t, on_image, topic_qos(t, "lockstep"))


def make_driver(node, camera_id: int) -> None:
    from multicam_common import topics
    from multicam_common.ros import convert
    from multicam_common.ros.qos import message_type, topic_qos

    own = topics.magnet_position(camera_id)
    writer = node.create_publisher(message_type(own), own, topic_qos(own, "lockstep"))
    fps = 30.0
    pending: dict[int, set[int]] = {}

    def on_command(i: int, message) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, fps)
        got = pending.setdefault(frame, set())
        got.add(i)
        if len(got) == 3:
            del pending[frame]
            header = convert.header(frame + 1, fps, topics.WALL_FRAME)
            writer.publish(convert.point_to_message((0.0, 0.0, 0.0), header))

    def on_peer(message) -> None:
        convert.frame_from_stamp(message.header.stamp, fps)

    for i in topics.CAMERA_IDS:
        cmd = topics.camera_cmd(i)
        node.create_subscription(
            message_type(cmd), cmd, lambda m, i=i: on_command(i, m), topic_qos(cmd, "lockstep")
        )
        if i != camera_id:
            peer = topics.magnet_position(i)
            node.create_subscription(message_type(peer), peer, on_peer, topic_qos(peer, "lockstep"))


def make_metrics(node) -> None:
    from sensor_msgs.msg import JointState

    from multicam_common import topics
    from multicam_common.ros.qos import message_type, topic_qos

    qos = topic_qos(topics.METRICS, "lockstep")
    writer = node.create_publisher(JointState, topics.METRICS, qos)

    def on_cloud(message) -> None:
        writer.publish(JointState(header=message.header))

    for t, callback in ((topics.TISSUE_POINTS, on_cloud), (topics.CAMERA_POSES, lambda m: None)):
        node.create_subscription(message_type(t), t, callback, topic_qos(t, "lockstep"))


def make_recorder(node, counts: dict) -> None:
    from multicam_common.ros.qos import GRAPH_TOPICS, message_type, topic_qos

    for spec in GRAPH_TOPICS:

        def on_message(data, name=spec.name) -> None:
            counts[name] = counts.get(name, 0) + 1

        node.create_subscription(
            message_type(spec.name),
            spec.name,
            on_message,
            topic_qos(spec.name, "lockstep"),
            raw=True,
        )


def run_role(role: str, frames: int) -> None:
    """One process of the skeleton: build its node(s) and spin until the run ends."""
    import rclpy
    from rclpy.node import Node

    from multicam_common.ros.executor import make_executor, spin_until
    from multicam_common.ros.memory import keep_freed_memory

    keep_freed_memory()
    rclpy.init()
    executor = make_executor()
    done: dict = {}
    names = {"core": ["sim", "policy", "driver1", "driver2", "driver3"]}.get(role, [role])
    for name in names:
        node = Node(f"floor_{name}", namespace="/multicam")
        executor.add_node(node)
        if name == "sim":
            make_sim(node, frames, done)
        elif name == "policy":
            make_policy(node)
        elif name.startswith("driver"):
            make_driver(node, int(name[-1]))
        elif name == "metrics":
            make_metrics(node)
        elif name == "recorder":
            make_recorder(node, {})
    deadline = time.monotonic() + 120.0 + frames / 50.0
    is_sim = "sim" in names
    spin_until(executor, lambda: done.get("finished") or time.monotonic() > deadline)
    if is_sim:
        if not done.get("finished"):
            raise SystemExit("the skeleton's lockstep loop stalled")
        print(f"RESULT {done['wall_s']:.6f}", flush=True)
    rclpy.try_shutdown()


def skeleton_result(lead: subprocess.Popen, processes: dict) -> dict | None:
    """The lead's wall time and each role's CPU over the loop (None: no result)."""
    from bench_graph import cpu_seconds  # (main put this folder on sys.path)

    cpu_start: dict[str, float] = {}
    for line in lead.stdout:
        if line.startswith("LOOP"):
            cpu_start = {role: cpu_seconds(p.pid) for role, p in processes.items()}
        elif line.startswith("RESULT"):
            cpu_end = {role: cpu_seconds(p.pid) for role, p in processes.items()}
            return {
                "wall_s": float(line.split()[1]),
                "cpu_s": {role: cpu_end[role] - cpu_start[role] for role in cpu_end},
            }
    return None


def skeleton_run(frames: int, compose: bool, domain_id: int, scratch: Path) -> dict:
    """Start the skeleton's processes, wait for the sim's result, return the figures."""
    from multicam_bringup.launcher import (
        LARGE_SEGMENT_MB,
        SMALL_SEGMENT_MB,
        fastdds_profile,
        graph_environment,
    )

    envs = {}
    for mb in (SMALL_SEGMENT_MB, LARGE_SEGMENT_MB):
        profile = scratch / f"fastdds_{mb}.xml"
        profile.write_text(fastdds_profile(mb))
        envs[mb] = graph_environment(domain_id, profile=profile)
    apart = ["sim", "policy", "driver1", "driver2", "driver3", "metrics", "recorder"]
    layout = ["core", "metrics", "recorder"] if compose else apart
    processes = {}
    for role in layout:
        segment = LARGE_SEGMENT_MB if role in ("sim", "core") else SMALL_SEGMENT_MB
        processes[role] = subprocess.Popen(
            [sys.executable, __file__, "--role", role, "--frames", str(frames)],
            env=envs[segment],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
    try:
        result = skeleton_result(processes["core" if compose else "sim"], processes)
    finally:  # however the run ended: a role left spinning would load every later figure
        for process in processes.values():
            process.terminate()
        for process in processes.values():
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
    if result is None:
        raise SystemExit("the skeleton produced no result")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--compose", default="both", choices=("no", "yes", "both"))
    parser.add_argument(
        "--role", choices=ROLES + ("driver1", "driver2", "driver3"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.frames < 2:
        parser.error(f"--frames must be at least 2, got {args.frames}")
    if args.role:
        run_role(args.role, args.frames)
        return
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_graph import in_process_fps
    from current import record

    from multicam_bringup.launcher import lease_domain_id

    load = os.getloadavg()[0]
    print(
        f"machine: {platform.machine()} {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, executor {os.environ.get('MULTICAM_EXECUTOR', 'events')}"
        f", load {load:.2f}"
    )
    core_fps = in_process_fps("random", 1000)
    print(f"\n== in-process episode (random, 1000 frames): {core_fps:.1f} frames/s")
    composes = {"no": [False], "yes": [True], "both": [False, True]}[args.compose]
    with tempfile.TemporaryDirectory(prefix="bench_floor_") as scratch:
        for compose in composes:
            with lease_domain_id() as domain_id:
                result = skeleton_run(args.frames, compose, domain_id, Path(scratch))
            fps = (args.frames - 1) / result["wall_s"]
            layout = "sim + policy + drivers in one process" if compose else "a process per node"
            print(f"\n== skeleton, {layout}, {args.frames} frames")
            record(
                f"floor.lockstep_fps.{'composed' if compose else 'processes'}",
                f"messaging floor: the same topology, no work in its nodes ({layout})",
                fps,
                f"{fps:.1f} frames/s = {fps / core_fps:.2f}x the in-process episode",
            )
            print(
                f"  lockstep throughput: {fps:.1f} frames/s = {fps / core_fps:.2f}x the "
                "in-process episode (messaging alone: the real graph's upper bound)"
            )
            for role, seconds in sorted(result["cpu_s"].items()):
                print(f"  CPU {role:<10} {1000 * seconds / (args.frames - 1):6.2f} ms per frame")
            total = sum(result["cpu_s"].values())
            print(f"  CPU whole    {1000 * total / (args.frames - 1):6.2f} ms per frame")


if __name__ == "__main__":
    main()
