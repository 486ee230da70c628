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
from multicam_metrics import bags

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
FPS = 30.0
FRAMES = 6
QOS = bags.make_qos("reliable", "volatile", "keep_all", 0)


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
        header=header(frame),
        height=120,
        width=160,
        fields=[
            field(name=n, offset=4 * i, datatype=7, count=1)
            for i, n in enumerate(topics.TISSUE_FIELDS)
        ],
        is_bigendian=False,
        point_step=24,
        row_step=24 * 160,
        data=np.frombuffer(cloud.tobytes(), np.uint8),
        is_dense=True,
    )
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
    with bags.BagWriter(path, **writer_options) as bag:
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
    record = bags.read_run(closed_bag)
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
    with bags.BagWriter(path, flush_interval_s=60.0) as bag:
        bag.add_topic(topics.CAMERA_POSES, "geometry_msgs/msg/PoseArray", [QOS])
        bag.write(topics.CAMERA_POSES, 5, poses_bytes(0))  # small: stays in the open chunk
        with bags.BagReader(path) as reader:
            assert reader.topics == {}  # nothing on disk yet
        bag.flush()
        with bags.BagReader(path) as reader:
            assert not reader.complete
            assert reader.topics[topics.CAMERA_POSES].message_count == 1
            assert [m.log_time_ns for m in reader.messages()] == [5]


def test_chunks_are_compressed_off_the_writer_s_thread_in_order(tmp_path: Path) -> None:
    import threading
    import time

    path = tmp_path / "worker"
    threads = []
    with bags.BagWriter(path, compression="zstd") as bag:
        storage = bag._writer.storage
        compress = storage.compressor

        def slow(data: bytes) -> bytes:  # a slow zstd: chunks wait for the worker
            threads.append(threading.get_ident())
            time.sleep(0.02)
            return compress(data)

        storage.compressor = slow
        bag.add_topic(topics.TISSUE_POINTS, "sensor_msgs/msg/PointCloud2", [QOS])
        for frame in range(12):  # a cloud fills a chunk: one chunk a frame
            bag.write(topics.TISSUE_POINTS, 10 + frame, cloud_bytes(frame, tool_weight(frame)))
    assert len(threads) >= 12 and threading.get_ident() not in threads
    verified = bags.checksums.verify(path / "worker.mcap")
    assert (verified.data_ok, verified.summary_ok) == (True, True)
    with bags.BagReader(path) as reader:
        assert reader.complete and reader.warnings == []
        stamps = [m.log_time_ns for m in reader.messages()]
    assert stamps == list(range(10, 22))
    assert bags.mcap_layout(path / "worker.mcap").compressions == ("zstd",)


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
        record = bags.read_run(torn)
    except bags.BagMissingTopicError:
        return  # cut before the first chunk holding the cloud and poses
    assert not record.complete
    assert any(w.startswith(bags.NOT_CLOSED) for w in record.warnings)
    assert record.frames_present <= FRAMES
    expected = [tool_weight(f) for f in range(record.frames_present)]
    np.testing.assert_array_equal(record.tool_weight, np.reshape(expected, (-1, 120, 160)))


def test_the_zstd_level_reaches_the_chunks_and_every_level_reads_back(tmp_path: Path) -> None:
    sizes = {}
    for level in (bags.ZSTD_LEVEL, 9):
        path = tmp_path / f"level_{level}"
        write_bag(path, compression="zstd", compression_level=level)
        assert bags.mcap_layout(path / f"level_{level}.mcap").compressions == ("zstd",)
        record = bags.read_run(path)
        np.testing.assert_array_equal(record.tool_weight, [tool_weight(f) for f in range(FRAMES)])
        sizes[level] = (path / f"level_{level}.mcap").stat().st_size
    assert sizes[9] < sizes[bags.ZSTD_LEVEL]  # the level is applied, not rosbags' default


def test_writer_rejects_a_zstd_level_out_of_range(tmp_path: Path) -> None:
    with pytest.raises(bags.BagError, match="compression level must be in .* got 23"):
        bags.BagWriter(tmp_path / "b", compression="zstd", compression_level=23)


def test_writer_refuses_to_overwrite_and_names_the_path(closed_bag: Path) -> None:
    with pytest.raises(bags.BagExistsError, match=str(closed_bag)):
        bags.BagWriter(closed_bag)


def test_writer_rejects_unknown_types_and_topics(tmp_path: Path) -> None:
    with bags.BagWriter(tmp_path / "b") as bag:
        with pytest.raises(bags.BagError, match="unknown message type"):
            bag.add_topic("/x", "no_msgs/msg/Nothing")
        with pytest.raises(bags.BagError, match="never added"):
            bag.write("/y", 0, b"")


def test_reader_errors_name_the_path_and_the_problem(tmp_path: Path) -> None:
    with pytest.raises(bags.BagNotFoundError, match="no such bag directory"):
        bags.read_run(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(bags.BagNotFoundError, match="neither metadata.yaml nor an .mcap"):
        bags.read_run(tmp_path / "empty")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(bags.BagCorruptError, match="bad magic"):
        bags.read_run(tmp_path / "junk")
    write_bag(tmp_path / "no_cloud", with_cloud=False)
    with pytest.raises(bags.BagMissingTopicError, match=topics.TISSUE_POINTS) as raised:
        bags.read_run(tmp_path / "no_cloud")
    assert str(tmp_path / "no_cloud") in str(raised.value)


def test_a_bag_without_episode_info_is_read_with_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "anonymous"
    with bags.BagWriter(path) as bag:
        bag.add_topic(topics.TISSUE_POINTS, "sensor_msgs/msg/PointCloud2", [QOS])
        bag.add_topic(topics.CAMERA_POSES, "geometry_msgs/msg/PoseArray", [QOS])
        bag.write(topics.TISSUE_POINTS, 1, cloud_bytes(0, tool_weight(0)))
        bag.write(topics.CAMERA_POSES, 1, poses_bytes(0))
    record = bags.read_run(path)
    assert record.algorithm == "unknown" and record.frames_present == 1
    assert any(topics.EPISODE_INFO in w for w in record.warnings)


def chunk_offsets(mcap: Path) -> list[tuple[int, int]]:
    """(start, length) of every chunk record, from the file's summary."""
    from mcap.reader import make_reader

    with mcap.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


def damaged_copy(bag: Path, tmp_path: Path, name: str, offset: int, size: int = 64) -> Path:
    """A copy of ``bag`` with ``size`` bytes at ``offset`` of its .mcap overwritten."""
    copy = tmp_path / name
    shutil.copytree(bag, copy)
    mcap = copy / f"{bag.name}.mcap"
    data = bytearray(mcap.read_bytes())
    data[offset : offset + size] = np.random.default_rng(offset).bytes(size)
    mcap.write_bytes(bytes(data))
    return copy


def test_the_writer_fills_every_crc_and_the_mcap_reader_checks_them(closed_bag: Path) -> None:
    from mcap.records import Chunk, DataEnd, Footer
    from mcap.stream_reader import StreamReader

    with (closed_bag / "closed.mcap").open("rb") as stream:
        records = list(StreamReader(stream, validate_crcs=True, emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) >= FRAMES and all(chunk.uncompressed_crc != 0 for chunk in chunks)
    (data_end,) = [r for r in records if isinstance(r, DataEnd)]
    (footer,) = [r for r in records if isinstance(r, Footer)]
    assert data_end.data_section_crc != 0 and footer.summary_crc != 0
    checks = bags.checksums.verify(closed_bag / "closed.mcap")
    assert (checks.data_ok, checks.summary_ok) == (True, True)


def test_a_chunk_that_fails_its_crc_is_skipped_and_the_lost_frames_are_named(
    closed_bag: Path, tmp_path: Path
) -> None:
    start, length = chunk_offsets(closed_bag / "closed.mcap")[3]
    damaged = damaged_copy(closed_bag, tmp_path, "damaged", start + length // 2)
    record = bags.read_run(damaged)
    assert not record.complete and record.cut_short
    damage = [w for w in record.warnings if w.startswith(bags.DAMAGED)]
    assert len(damage) == 1 and f"byte {start}" in damage[0] and "1 chunks skipped" in damage[0]
    (lost,) = [w for w in record.warnings if w.startswith("frames lost")]
    missing = sorted(set(range(FRAMES)) - set(range(record.frames_present)))
    assert record.frames_present < FRAMES and str(record.frames_present) in lost
    np.testing.assert_array_equal(
        record.tool_weight, [tool_weight(f) for f in range(record.frames_present)]
    )
    assert missing  # the frames the chunk held are not taken for read
    with bags.BagReader(damaged) as reader:
        assert reader.damaged and not reader.complete


def test_damage_outside_every_chunk_is_detected_and_every_frame_still_read(
    closed_bag: Path, tmp_path: Path
) -> None:
    mcap = closed_bag / "closed.mcap"
    start, length = chunk_offsets(mcap)[1]
    index = damaged_copy(closed_bag, tmp_path, "index", start + length + 12, size=4)
    summary_start = bags.checksums.read_end(mcap).summary_start
    summary = damaged_copy(closed_bag, tmp_path, "summary", summary_start + 20, size=8)
    for bag, problem in ((index, "data section"), (summary, "summary")):
        record = bags.read_run(bag)
        assert record.frames_present == FRAMES and not record.complete
        (damage,) = [w for w in record.warnings if w.startswith(bags.DAMAGED)]
        assert f"the {problem} fails its CRC" in damage, damage


def test_a_truncated_bag_reads_the_same_with_or_without_its_metadata(
    closed_bag: Path, tmp_path: Path
) -> None:
    records = {}
    for keep in (True, False):
        bag = tmp_path / f"truncated_{keep}"
        shutil.copytree(closed_bag, bag)
        mcap = bag / "closed.mcap"
        mcap.write_bytes(mcap.read_bytes()[: int(mcap.stat().st_size * 0.9)])
        if not keep:
            (bag / "metadata.yaml").unlink()
        records[keep] = bags.read_run(bag)
        assert not records[keep].complete
        assert records[keep].warnings[0].startswith(bags.NOT_CLOSED)
    assert records[True].frames_present == records[False].frames_present >= 0.8 * FRAMES - 1
    np.testing.assert_array_equal(records[True].tool_weight, records[False].tool_weight)


def cloud_with_fields(frame: int, names: str) -> bytes:
    field = T["sensor_msgs/msg/PointField"]
    message = T["sensor_msgs/msg/PointCloud2"](
        header=header(frame),
        height=1,
        width=2,
        fields=[field(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate(names)],
        is_bigendian=False,
        point_step=4 * len(names),
        row_step=8 * len(names),
        data=np.zeros(8 * len(names), np.uint8),
        is_dense=True,
    )
    return bytes(STORE.serialize_cdr(message, "sensor_msgs/msg/PointCloud2"))


def test_messages_that_do_not_conform_are_skipped_counted_and_flag_the_run(
    tmp_path: Path, closed_bag: Path
) -> None:
    from multicam_metrics.health import summarise_health

    path = tmp_path / "intruded"
    wrong_frame = T["std_msgs/msg/Header"](stamp=header(3).stamp, frame_id="map")
    point, quaternion = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
    nan_pose = T["geometry_msgs/msg/Pose"](
        position=point(x=float("nan"), y=0.0, z=0.1),
        orientation=quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
    )
    nan_poses = bytes(
        STORE.serialize_cdr(
            T["geometry_msgs/msg/PoseArray"](header=header(4), poses=[nan_pose] * 3),
            "geometry_msgs/msg/PoseArray",
        )
    )
    moved = STORE.deserialize_cdr(cloud_bytes(3, tool_weight(3)), "sensor_msgs/msg/PointCloud2")
    moved.header = wrong_frame
    with bags.BagWriter(path) as bag:
        bag.add_topic(topics.TISSUE_POINTS, "sensor_msgs/msg/PointCloud2", [QOS])
        bag.add_topic(topics.CAMERA_POSES, "geometry_msgs/msg/PoseArray", [QOS])
        bag.add_topic(topics.EPISODE_INFO, "std_msgs/msg/String", [QOS])
        bag.write(topics.EPISODE_INFO, 1, info_bytes())
        for frame in range(FRAMES):
            if frame == 2:  # a foreign cloud with other fields, before the sim's
                bag.write(topics.TISSUE_POINTS, 9, cloud_with_fields(2, "abc"))
            if frame == 3:
                serialised = STORE.serialize_cdr(moved, "sensor_msgs/msg/PointCloud2")
                bag.write(topics.TISSUE_POINTS, 9, bytes(serialised))
            if frame == 4:
                bag.write(topics.CAMERA_POSES, 9, nan_poses)
            bag.write(topics.TISSUE_POINTS, 10 + frame, cloud_bytes(frame, tool_weight(frame)))
            bag.write(topics.CAMERA_POSES, 10 + frame, poses_bytes(frame))
            if frame == 1:  # a second cloud for the frame: the first is the frame's
                bag.write(topics.TISSUE_POINTS, 11, cloud_bytes(1, tool_weight(5)))
    record = bags.read_run(path)
    plain = bags.read_run(closed_bag)
    assert record.frames_present == FRAMES
    np.testing.assert_array_equal(record.tool_weight, plain.tool_weight)
    np.testing.assert_array_equal(record.camera_wall_mm, plain.camera_wall_mm)
    assert record.rejected == {
        topics.TISSUE_POINTS: {"duplicate": 1, "frame_id": 1, "malformed": 1},
        topics.CAMERA_POSES: {"not_finite": 1},
    }
    assert any(w.startswith("skipped 4 messages that do not conform") for w in record.warnings)
    health = summarise_health(record)
    assert health["flagged"] and health["flags"] == ["rejected"]
    assert summarise_health(plain)["flagged"] is False


WRITE_UNTIL_FULL = """
import resource, sys
import numpy as np
sys.path.insert(0, {test_dir!r})
from test_bagio import cloud_bytes, tool_weight, QOS
from multicam_common import topics
from multicam_metrics import bags
resource.setrlimit(resource.RLIMIT_FSIZE, (3_000_000, 3_000_000))
bag = bags.BagWriter({path!r}).open()
bag.add_topic(topics.TISSUE_POINTS, "sensor_msgs/msg/PointCloud2", [QOS])
try:
    for frame in range(100):
        bag.write(topics.TISSUE_POINTS, 10 + frame, cloud_bytes(frame, tool_weight(frame)))
except bags.BagWriteError as error:
    print(error.kept[topics.TISSUE_POINTS], error.kept_bytes)
    print(error)
"""


def test_a_write_that_fails_cuts_the_bag_back_to_its_last_complete_chunk(tmp_path: Path) -> None:
    import subprocess
    import sys

    script = WRITE_UNTIL_FULL.format(test_dir=str(Path(__file__).parent), path=str(tmp_path / "b"))
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    kept_line, message = result.stdout.strip().splitlines()
    kept, kept_bytes = (int(value) for value in kept_line.split())
    assert 0 < kept < 100 and "file too large" in message and "not closed" in message, message
    assert (tmp_path / "b" / "b.mcap").stat().st_size == kept_bytes <= 3_000_000
    assert not (tmp_path / "b" / "metadata.yaml").exists()
    with bags.BagReader(tmp_path / "b") as reader:  # a clean unclosed bag: nothing torn
        assert reader.topics[topics.TISSUE_POINTS].message_count == kept
        assert "0 trailing bytes ignored" in reader.warnings[0]
