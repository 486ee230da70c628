"""Bag io throughput: write (none / zstd chunks), read_run on a closed and a torn bag.

    .venv/bin/python benchmarks/bench_bagio.py [--frames 200]

Frames are synthetic but graph-shaped (a 120 x 160 tissue cloud, an rgb8 state image and
camera poses a frame), serialised to CDR with the rosbags type store; no ROS needed.
Prints MB/s and frames/s; asserts nothing.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from multicam_common import topics
from multicam_metrics import bags

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
QOS = bags.make_qos("reliable", "volatile", "keep_all", 0)


def frame_messages(frame: int, rng: np.random.Generator) -> dict[str, tuple[str, bytes]]:
    ns = round(frame * 1e9 / 30)
    stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="abdomen")
    cloud = np.zeros((120, 160), dtype=[(name, "<f4") for name in topics.TISSUE_FIELDS])
    for name in topics.TISSUE_FIELDS:
        cloud[name] = rng.random((120, 160), dtype=np.float32)
    cloud["n_views"] = rng.integers(0, 4, (120, 160))
    field = T["sensor_msgs/msg/PointField"]
    fields = [
        field(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate(topics.TISSUE_FIELDS)
    ]
    points = T["sensor_msgs/msg/PointCloud2"](
        header=header,
        height=120,
        width=160,
        fields=fields,
        is_bigendian=False,
        point_step=24,
        row_step=24 * 160,
        data=np.frombuffer(cloud.tobytes(), np.uint8),
        is_dense=True,
    )
    image = T["sensor_msgs/msg/Image"](
        header=header,
        height=120,
        width=160,
        encoding="rgb8",
        is_bigendian=0,
        step=480,
        data=rng.integers(0, 256, 120 * 160 * 3).astype(np.uint8),
    )
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=0.001 * frame, y=0.0, z=0.1),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    poses = T["geometry_msgs/msg/PoseArray"](header=header, poses=[pose, pose, pose])
    messages = {
        topics.TISSUE_POINTS: ("sensor_msgs/msg/PointCloud2", points),
        topics.STATE_IMAGE: ("sensor_msgs/msg/Image", image),
        topics.CAMERA_POSES: ("geometry_msgs/msg/PoseArray", poses),
    }
    return {t: (kind, bytes(STORE.serialize_cdr(m, kind))) for t, (kind, m) in messages.items()}


def write(path: Path, frames: list[dict[str, tuple[str, bytes]]], compression: str) -> float:
    started = time.perf_counter()
    with bags.BagWriter(path, compression=compression) as bag:
        for topic, (kind, _) in frames[0].items():
            bag.add_topic(topic, kind, [QOS])
        for index, frame in enumerate(frames):
            for topic, (_, data) in frame.items():
                bag.write(topic, index, data)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200, help="frames to write")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    frames = [frame_messages(f, rng) for f in range(args.frames)]
    payload_mb = sum(len(d) for frame in frames for _, d in frame.values()) / 1e6
    with tempfile.TemporaryDirectory() as tmp:
        for compression in bags.COMPRESSIONS:
            path = Path(tmp) / f"bag_{compression}"
            seconds = write(path, frames, compression)
            size_mb = sum(p.stat().st_size for p in path.iterdir()) / 1e6
            print(
                f"write {compression:5s}: {payload_mb / seconds:7.1f} MB/s "
                f"({args.frames / seconds:6.0f} frames/s), bag {size_mb:.1f} MB "
                f"for {payload_mb:.1f} MB of messages"
            )
        closed = Path(tmp) / "bag_none"
        started = time.perf_counter()
        record = bags.read_run(closed)
        seconds = time.perf_counter() - started
        print(f"read_run closed: {record.frames_present / seconds:6.0f} frames/s")
        torn = Path(tmp) / "torn"
        torn.mkdir()
        data = (closed / "bag_none.mcap").read_bytes()
        (torn / "torn.mcap").write_bytes(data[: int(len(data) * 0.9)])
        started = time.perf_counter()
        record = bags.read_run(torn)
        seconds = time.perf_counter() - started
        print(
            f"read_run torn (90% of the file): {record.frames_present} of {args.frames} frames, "
            f"{record.frames_present / seconds:6.0f} frames/s"
        )
        shutil.rmtree(torn)


if __name__ == "__main__":
    main()
