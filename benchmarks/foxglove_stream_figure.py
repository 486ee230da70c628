"""What `multicam run --foxglove` streams, rendered with matplotlib (docs/recording.md).

The Foxglove app cannot be fetched on this machine, so no screenshot of it can be made.
This script runs a real graph with the live view, receives its stream as the Foxglove app
would (:class:`multicam_metrics.bags.foxglove_client.FoxgloveClient`), decodes the CDR bytes
with rclpy and draws the panels of docs/foxglove_layout.json from them: the tissue cloud
coloured by n_views with the camera poses, the state image, and the M_R / M_J plots.
It prints what it received.

    .venv/bin/python benchmarks/foxglove_stream_figure.py --out docs/figures/foxglove_stream.png
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from geometry_msgs.msg import PoseArray  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import Image, JointState, PointCloud2  # noqa: E402
from websockets.exceptions import ConnectionClosed  # noqa: E402

from multicam_common import topics  # noqa: E402
from multicam_common.ros import convert  # noqa: E402
from multicam_metrics.bags.foxglove_client import FoxgloveClient  # noqa: E402

FPS = 30.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def stream_of_a_run(algorithm: str, frames: int) -> FoxgloveClient:
    """Everything a Foxglove client received from one `multicam run --foxglove`."""
    port = free_port()
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with tempfile.TemporaryDirectory(prefix="foxglove-figure-") as out:
        run = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "multicam_bringup.cli",
                "run",
                "--algorithm",
                algorithm,
                "--frames",
                str(frames),
                "--foxglove",
                str(port),
                "--out",
                out,
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        client = FoxgloveClient(port, gave_up=lambda: run.poll() is not None)
        try:
            while run.poll() is None:
                client.pump(time.monotonic() + 1.0)
        except ConnectionClosed:
            pass  # the graph shut down at the end of the episode
        run.wait()
    return client


def frame_of(header) -> int:
    return convert.frame_from_stamp(header.stamp, FPS)


def draw(client: FoxgloveClient, path: Path, algorithm: str) -> None:
    cloud_message = deserialize_message(client.messages[topics.TISSUE_POINTS][-1], PointCloud2)
    cloud = convert.cloud_from_message(cloud_message)
    n_views = convert.cloud_channels(cloud)[0]
    poses = deserialize_message(client.messages[topics.CAMERA_POSES][-1], PoseArray)
    positions, axes = convert.poses_from_message(poses)
    image = convert.image_from_message(
        deserialize_message(client.messages[topics.STATE_IMAGE][-1], Image)
    )
    metrics = {}
    for raw in client.messages[topics.METRICS]:
        message = deserialize_message(raw, JointState)
        metrics[frame_of(message.header)] = convert.named_values_from_message(message)
    frames = sorted(metrics)
    shown = frame_of(cloud_message.header)

    figure = plt.figure(figsize=(13, 7.5))
    grid = figure.add_gridspec(3, 2, width_ratios=(2, 1))
    scene = figure.add_subplot(grid[:, 0], projection="3d")
    step = 3  # every 3rd point each way: 2,000 of the 19,200
    points = cloud[::step, ::step]
    dots = scene.scatter(
        points["x"].ravel() * 1000,
        points["y"].ravel() * 1000,
        points["z"].ravel() * 1000,
        c=n_views[::step, ::step].ravel(),
        cmap="turbo",
        vmin=0,
        vmax=3,
        s=4,
    )
    scene.quiver(*(positions * 1000).T, *(axes * 25).T, color="k", linewidth=2)
    scene.scatter(*(positions * 1000).T, color="k", s=30, depthshade=False)
    for index, position in enumerate(positions * 1000, start=1):
        scene.text(*position, f" camera {index}", fontsize=9)
    scene.set(xlabel="x mm", ylabel="y mm", zlabel="z mm")
    scene.set_title(f"{topics.TISSUE_POINTS} (n_views) and {topics.CAMERA_POSES}, frame {shown}")
    figure.colorbar(dots, ax=scene, shrink=0.5, label="n_views (cameras seeing the point)")

    panel = figure.add_subplot(grid[0, 1])
    panel.imshow(image, interpolation="nearest")
    panel.set_title(f"{topics.STATE_IMAGE} (R n_views, G staleness, B tool)", fontsize=9)
    panel.axis("off")
    plot = figure.add_subplot(grid[1, 1])
    plot.plot(frames, [metrics[f]["M_R"] for f in frames])
    plot.set(ylabel="M_R", title=f"{topics.METRICS}: M_R")
    plot = figure.add_subplot(grid[2, 1])
    for camera in topics.CAMERA_IDS:
        plot.plot(
            frames, [metrics[f][f"M_J_camera{camera}"] for f in frames], label=f"camera {camera}"
        )
    plot.set(xlabel="frame", ylabel="M_J", title=f"{topics.METRICS}: M_J")
    plot.legend(fontsize=8)
    figure.suptitle(
        f"What `multicam run --algorithm {algorithm} --foxglove` streamed, drawn with matplotlib "
        "from the received WebSocket messages (not a Foxglove screenshot)",
        fontsize=10,
    )
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algorithm", default="jerk")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path("docs/figures/foxglove_stream.png"))
    args = parser.parse_args()
    client = stream_of_a_run(args.algorithm, args.frames)
    counts = {topic: len(messages) for topic, messages in sorted(client.messages.items())}
    for topic, count in counts.items():
        print(f"{topic:40s} {count:6d} messages")
    draw(client, args.out, args.algorithm)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
