"""bagio without ROS: the writer's flush policy, torn files, named errors, lossless encoding.

Messages are serialised with the rosbags type store (CDR, as rclpy would put them on the
wire), so these tests need no DDS.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from multicam_common import topics
from multicam_metrics import bagio

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
FPS = 30.0
FRAMES = 6
QOS = bagio.make_qos("reliable", "volatile", "keep_all", 0)


def header(frame: int):
    nanoseconds = round(frame * 1e9 / FPS)
    stamp = T["builtin_interfaces/msg/Time"](sec=nanoseconds // 10**9, nanosec=nanoseconds % 10**9)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="abdomen")


def cloud_bytes(frame: int, tool_weight_u8: np.ndarray) -> bytes:
    cloud = np.zeros((120, 160), dtype=[(name, "<f4") for name in topics.TISSUE_FIELDS])
    cloud["n_views"] = frame % 4
    cloud["tool_weight"] = tool_weight_u8.astype(np.float32) / np.float32(255.0)
    field = T["sensor_msgs/msg/PointField"]
    message = T["sensor_msgs/msg/PointCloud2"](
        header=header(frame), height=120, width=160,
        fields=[field(name=n, offset=4 * i, datatype=7, count=1)
                for i, n in enumerate(topics.TISSUE_FIELDS)],
        is_bigendian=False, point_step=24, row_step=24 * 160,
        data=np.frombuffer(cloud.tobytes(), np.uint8), is_dense=True,
    )  # fmt: skip
    return bytes(STORE.serialize_cdr(message, "sensor_msgs/msg/PointCloud2"))


def poses_bytes(frame: int) -> bytes:
    point, quaternion = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    poses = [
        T["geometry_msgs/msg/Pose"](
            position=point(x=(i + frame) * 1e-3, y=-0.0075, z=0.1),
            orientation=quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
        )
        for i in range(3)
    ]
    message = T["geometry_msgs/msg/PoseArray"](header=header(frame), poses=poses)
    return bytes(STORE.serialize_cdr(message, "geometry_msgs/msg/PoseArray"))


def info_bytes() -> bytes:
    info = {"algorithm": "static", "seed": 7, "frames": FRAMES, "fps": FPS}
    message = T["std_msgs/msg/String"](data=json.dumps(info))
    return bytes(STORE.serialize_cdr(message, "std_msgs/msg/String"))


def tool_weight(frame: int) -> np.ndarray:
    return ((np.arange(120 * 160) + frame) % 256).astype(np.uint8).reshape(120, 160)


def write_bag(
    path: Path, frames: int = FRAMES, with_cloud: bool = True, **writer_options: object
) -> None:
    with bagio.BagWriter(path, **writer_options) as bag:
        if with_cloud:
            bag.add_topic(topics.TISSUE_POINTS, "sensor_msgs/msg/PointCloud2", [QOS])
        bag.add_topic(topics.CAMERA_POSES, "geometry_msgs/msg/PoseArray", [QOS])
        bag.add_topic(topics.EPISODE_INFO, "std_msgs/msg/String", [QOS])
        bag.write(topics.EPISODE_INFO, 1, info_bytes())
        for frame in range(frames):
            if with_cloud:
                bag.write(topics.TISSUE_POINTS, 10 + frame, cloud_bytes(frame, tool_weight(frame)))
            bag.write(topics.CAMERA_POSES, 10 + frame, poses_bytes(frame))


@pytest.fixture(scope="module")
def closed_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bags") / "closed"
    write_bag(path)
    return path


def test_closed_bag_reads_back_every_frame_losslessly(closed_bag: Path) -> None:
    record = bagio.read_run(closed_bag)
    assert record.complete and record.frames_present == FRAMES
    np.testing.assert_array_equal(record.tool_weight, [tool_weight(f) for f in range(FRAMES)])
    np.testing.assert_array_equal(record.n_views[:, 0, 0], [f % 4 for f in range(FRAMES)])
    np.testing.assert_array_equal(record.camera_wall_mm[2, :, 0], [2.0, 3.0, 4.0])
    assert (record.algorithm, record.seed) == ("static", 7)


def test_every_uint8_tool_weight_survives_the_float32_cloud() -> None:
    values = np.arange(256, dtype=np.uint8)
    weights = values.astype(np.float32) / np.float32(255.0)
    assert np.array_equal(np.rint(255.0 * weights.astype(np.float64)).astype(np.uint8), values)


def test_a_flushed_message_is_on_disk_before_the_bag_is_closed(tmp_path: Path) -> None:
    path = tmp_path / "open"
    with bagio.BagWriter(path, flush_interval_s=60.0) as bag:
        bag.add_topic(topics.CAMERA_POSES, "geometry_msgs/msg/PoseArray", [QOS])
        bag.write(topics.CAMERA_POSES, 5, poses_bytes(0))  # small: stays in the open chunk
        with bagio.BagReader(path) as reader:
            assert reader.topics == {}  # nothing on disk yet
        bag.flush()
        with bagio.BagReader(path) as reader:
            assert not reader.complete
            assert reader.topics[topics.CAMERA_POSES].message_count == 1
            assert [m.log_time_ns for m in reader.messages()] == [5]


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(fraction=st.floats(min_value=0.0, max_value=1.0))
def test_a_torn_mcap_reads_a_prefix_of_the_frames_and_says_it_was_not_closed(
    closed_bag: Path, tmp_path: Path, fraction: float
) -> None:
    full = (closed_bag / "closed.mcap").read_bytes()
    torn = tmp_path / f"torn_{fraction:.6f}"
    shutil.rmtree(torn, ignore_errors=True)
    torn.mkdir()
    (torn / "torn.mcap").write_bytes(full[: max(8, int(len(full) * fraction))])
    try:
        record = bagio.read_run(torn)
    except bagio.BagMissingTopicError:
        return  # cut before the first chunk holding the cloud and poses
    assert not record.complete
    assert any(w.startswith(bagio.NOT_CLOSED) for w in record.warnings)
    assert record.frames_present <= FRAMES
    expected = [tool_weight(f) for f in range(record.frames_present)]
    np.testing.assert_array_equal(record.tool_weight, np.reshape(expected, (-1, 120, 160)))


def test_the_zstd_level_reaches_the_chunks_and_every_level_reads_back(tmp_path: Path) -> None:
    sizes = {}
    for level in (bagio.ZSTD_LEVEL, 9):
        path = tmp_path / f"level_{level}"
        write_bag(path, compression="zstd", compression_level=level)
        assert bagio.mcap_layout(path / f"level_{level}.mcap").compressions == ("zstd",)
        record = bagio.read_run(path)
        np.testing.assert_array_equal(record.tool_weight, [tool_weight(f) for f in range(FRAMES)])
        sizes[level] = (path / f"level_{level}.mcap").stat().st_size
    assert sizes[9] < sizes[bagio.ZSTD_LEVEL]  # the level is applied, not rosbags' default


def test_writer_rejects_a_zstd_level_out_of_range(tmp_path: Path) -> None:
    with pytest.raises(bagio.BagError, match="compression level must be in .* got 23"):
        bagio.BagWriter(tmp_path / "b", compression="zstd", compression_level=23)


def test_writer_refuses_to_overwrite_and_names_the_path(closed_bag: Path) -> None:
    with pytest.raises(bagio.BagExistsError, match=str(closed_bag)):
        bagio.BagWriter(closed_bag)


def test_writer_rejects_unknown_types_and_topics(tmp_path: Path) -> None:
    with bagio.BagWriter(tmp_path / "b") as bag:
        with pytest.raises(bagio.BagError, match="unknown message type"):
            bag.add_topic("/x", "no_msgs/msg/Nothing")
        with pytest.raises(bagio.BagError, match="never added"):
            bag.write("/y", 0, b"")


def test_reader_errors_name_the_path_and_the_problem(tmp_path: Path) -> None:
    with pytest.raises(bagio.BagNotFoundError, match="no such bag directory"):
        bagio.read_run(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(bagio.BagNotFoundError, match="neither metadata.yaml nor an .mcap"):
        bagio.read_run(tmp_path / "empty")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(bagio.BagCorruptError, match="bad magic"):
        bagio.read_run(tmp_path / "junk")
    write_bag(tmp_path / "no_cloud", with_cloud=False)
    with pytest.raises(bagio.BagMissingTopicError, match=topics.TISSUE_POINTS) as raised:
        bagio.read_run(tmp_path / "no_cloud")
    assert str(tmp_path / "no_cloud") in str(raised.value)


def test_a_bag_without_episode_info_is_read_with_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "anonymous"
    with bagio.BagWriter(path) as bag:
        bag.add_topic(topics.TISSUE_POINTS, "sensor_msgs/msg/PointCloud2", [QOS])
        bag.add_topic(topics.CAMERA_POSES, "geometry_msgs/msg/PoseArray", [QOS])
        bag.write(topics.TISSUE_POINTS, 1, cloud_bytes(0, tool_weight(0)))
        bag.write(topics.CAMERA_POSES, 1, poses_bytes(0))
    record = bagio.read_run(path)
    assert record.algorithm == "unknown" and record.frames_present == 1
    assert any(topics.EPISODE_INFO in w for w in record.warnings)
