"""Messages <-> arrays for the graph: exact round trips, named errors, frame pairing.

Messages are serialised to CDR and back with rclpy, as they cross the wire.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image, PointCloud2, PointField

from multicam_common import topics
from multicam_common.names import OBSERVATION_KINDS
from multicam_common.ros import convert
from multicam_common.ros.qos import GRAPH_TOPICS, QosError, message_type, topic_qos
from multicam_common.sync import FrameAssembler
from multicam_common.units import quantise_mm
from multicam_policy.observation_builder import ObservationBuilder
from multicam_sim.config import SceneConfig
from multicam_sim.nodes.sim_messages import frame_messages
from multicam_sim.simulation import Simulation

FPS = 30.0


def wire(message):
    """The message after a trip through CDR (what a subscriber receives)."""
    return deserialize_message(serialize_message(message), type(message))


@given(st.integers(min_value=0, max_value=10_000_000))
def test_frame_stamp_round_trip_is_exact(frame):
    assert convert.frame_from_stamp(convert.stamp_from_frame(frame, FPS), FPS) == frame


def test_negative_frame_has_no_stamp():
    with pytest.raises(convert.ConversionError, match="frame index"):
        convert.stamp_from_frame(-1, FPS)


def test_cloud_channels_come_back_exactly_for_every_uint8_value():
    values = np.arange(256, dtype=np.uint8).reshape(16, 16)
    state = np.stack([values, values[::-1], values.T], axis=-1)
    n_views = (values % 4).astype(np.uint8)
    cloud = convert.tissue_cloud(np.zeros((16, 16, 3)), n_views, state)
    header = convert.header(3, FPS, topics.WORLD_FRAME)
    back = convert.cloud_from_message(wire(convert.cloud_to_message(cloud, header)))
    got_views, got_blue, got_green = convert.cloud_channels(back)
    np.testing.assert_array_equal(got_views, n_views)
    np.testing.assert_array_equal(got_blue, state[..., 2])
    np.testing.assert_array_equal(got_green, state[..., 1])


def test_cloud_with_foreign_fields_is_refused_by_name():
    message = PointCloud2(height=1, width=1, point_step=4, row_step=4)
    message.fields = [PointField(name="intensity", offset=0, datatype=PointField.FLOAT32, count=1)]
    message.data = bytes(4)
    with pytest.raises(convert.ConversionError, match="cloud fields"):
        convert.cloud_from_message(message)


def test_image_round_trip_and_wrong_encoding():
    rgb = np.random.default_rng(0).integers(0, 256, (12, 16, 3), dtype=np.uint8)
    header = convert.header(0, FPS, topics.WORLD_FRAME)
    np.testing.assert_array_equal(
        convert.image_from_message(wire(convert.image_to_message(rgb, header))), rgb
    )
    with pytest.raises(convert.ConversionError, match="rgb8"):
        convert.image_from_message(Image(encoding="bgr8"))


@settings(max_examples=50)
@given(st.lists(st.integers(-60_000_000, 60_000_000), min_size=6, max_size=6))
def test_wall_positions_survive_metres_on_the_wire(nanometres):
    wall_mm = quantise_mm(np.array(nanometres, dtype=np.float64).reshape(3, 2) / 1e6)
    positions_m = np.concatenate([wall_mm / 1000.0, np.full((3, 1), 0.1)], axis=1)
    axes = np.tile([0.0, 0.0, -1.0], (3, 1))
    message = wire(convert.poses_to_message(positions_m, axes, convert.header(0, FPS, "abdomen")))
    positions, got_axes = convert.poses_from_message(message)
    np.testing.assert_array_equal(convert.wall_mm_from_poses(positions), wall_mm)
    np.testing.assert_array_equal(convert.positions_from_poses(message), positions)
    np.testing.assert_allclose(got_axes, axes, atol=1e-12)


def test_named_values_keep_names_and_values():
    values = {"M_V": 0.5, "M_R": 0.25, "M_J_all": 64.0}
    message = wire(convert.named_values_to_message(values, convert.header(1, FPS, "abdomen")))
    assert convert.named_values_from_message(message) == values
    message.position = [1.0]
    with pytest.raises(convert.ConversionError, match="names but"):
        convert.named_values_from_message(message)


def test_frame_assembler_releases_complete_frames_in_order_and_counts_losses():
    pairs = FrameAssembler(("cloud", "poses"))
    assert pairs.add(0, "cloud", "c0") is None
    assert pairs.add(0, "poses", "p0") == {"cloud": "c0", "poses": "p0"}
    assert pairs.add(1, "cloud", "c1") is None  # frame 1 never gets its poses
    assert pairs.add(2, "cloud", "c2") is None
    assert pairs.add(2, "poses", "p2") == {"cloud": "c2", "poses": "p2"}
    assert pairs.dropped_frames == 1
    assert pairs.add(1, "poses", "late") is None and pairs.stale_messages == 1
    assert pairs.latest_frame("poses") == 2
    with pytest.raises(KeyError, match="unknown part"):
        pairs.add(3, "image", None)


def test_every_graph_topic_has_a_profile_and_a_message_type():
    for spec in GRAPH_TOPICS:
        assert message_type(spec.name).__name__ == spec.type_name.rsplit("/", 1)[1]
        for mode in ("lockstep", "realtime"):
            assert topic_qos(spec.name, mode) is not None
    with pytest.raises(QosError, match="not a multicam graph topic"):
        topic_qos("/elsewhere")
    with pytest.raises(QosError, match="mode"):
        topic_qos(topics.ESTOP, "fast")


def decode(kind: str, messages: dict) -> dict:
    """What the policy node decodes from the messages its kind subscribes to."""
    parts = {}
    for topic in topics.NEEDED_TOPICS[kind]:
        received = wire(messages[topic])
        if topic == topics.STATE_IMAGE:
            parts["state"] = convert.image_from_message(received)
        elif topic == topics.CAMERA_POSES:
            parts["cameras_m"] = convert.poses_from_message(received)[0]
            parts["wall_mm"] = convert.wall_mm_from_poses(parts["cameras_m"])
        elif topic == topics.TOOL_POSE:
            parts["tool_tip_m"] = convert.pose_from_message(received)[0]
        else:
            cloud = convert.cloud_from_message(received)
            parts["tissue_m"] = np.stack([cloud["x"], cloud["y"], cloud["z"]], axis=-1)
    return parts


@pytest.mark.parametrize("kind", OBSERVATION_KINDS)
def test_observations_rebuilt_from_messages_equal_the_simulations(kind):
    config = SceneConfig()
    simulation = Simulation(config, seed=1000)
    builder = ObservationBuilder(kind, config)
    rng = np.random.default_rng(3)
    frame = simulation.reset()
    for _ in range(9):  # past the 7-frame motion history
        messages = frame_messages(frame, config.fps)
        got = builder.build(frame.index, **decode(kind, messages))
        expected = simulation.observation(kind, frame)
        if isinstance(expected, dict):
            for key in expected:
                np.testing.assert_array_equal(got[key], expected[key], err_msg=key)
        else:
            assert got.dtype == expected.dtype
            np.testing.assert_array_equal(got, expected)
        frame = simulation.step(rng.integers(-1, 2, size=6))


@settings(max_examples=200)
@given(
    st.lists(st.floats(-1e6, 1e6, allow_subnormal=False), min_size=3, max_size=3),
    st.lists(st.floats(-1e6, 1e6, allow_subnormal=False), min_size=3, max_size=3),
)
def test_the_plain_float_cross_product_has_the_bits_of_numpys(a, b):
    # quaternion_from_axes uses it for every pose the sim publishes: the bag keeps its bits
    a, b = np.array(a), np.array(b)
    assert convert._cross(a, b) == tuple(np.cross(a, b).tolist())


def test_a_lockstep_reader_waits_for_a_lagging_topic_instead_of_dropping_frames():
    # The metrics node in lockstep: 900 poses came before the first cloud was handled.
    capped, waiting = (
        FrameAssembler(("cloud", "poses"), 256),
        FrameAssembler(("cloud", "poses"), None),
    )
    for pairs in (capped, waiting):
        for frame in range(900):
            assert pairs.add(frame, "poses", frame) is None
    assert capped.dropped_frames == 900 - 256
    assert waiting.dropped_frames == 0
    released = [waiting.add(frame, "cloud", frame) for frame in range(900)]
    assert [parts["poses"] for parts in released] == list(range(900))
    assert [capped.add(frame, "cloud", frame) for frame in range(644)] == [None] * 644
