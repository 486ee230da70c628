"""The multicam node graph (docs/ros_graph.md) as data: which nodes, with which parameters.

Both starters use it, so they start the same graph: our launcher (``multicam run``) and
``launch/multicam.launch.py`` under a full ROS install.

The sim waits before frame 0 until every observation topic has as many matched
subscribers as this graph has readers of it (the recorder and the live view read them
all, the metrics node the cloud and the poses, the policy what its algorithm observes),
so no reader misses frame 0.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from multicam_bringup.errors import MulticamBringupError
from multicam_bringup.launcher import LARGE_SEGMENT_MB, NodeSpec
from multicam_common import topics
from multicam_common.names import ALGORITHMS, MODES, OBSERVATION_KIND, TEST_SEED
from multicam_common.topics import OBSERVATION_TOPICS

DRIVER_BACKENDS = ("sim", "bridge", "ros2_control")
RECORDER_LINGER_S = 1.0
POLICY_NODE = f"{topics.NAMESPACE}/policy_node"  # the drivers' command_source
DRIVER_NAMES = tuple(f"magnet_driver_{camera_id}" for camera_id in topics.CAMERA_IDS)
SIM_NODE = f"{topics.NAMESPACE}/sim_node"  # the policy's and metrics node's observation_source


class GraphOptionsError(MulticamBringupError, ValueError):
    """A run option is out of range (the message names it)."""


@dataclass(frozen=True)
class RunOptions:
    """Everything that defines one graph run (the ``multicam run`` flags)."""

    out_dir: Path
    algorithm: str = "static"
    seed: int = TEST_SEED
    frames: int = 1000
    mode: str = "lockstep"
    driver_backend: str = "sim"
    checkpoint: str = ""
    planner_settings: str = ""  # "NAME=VALUE ..." (multicam_policy.planner.parse_settings)
    config_file: str = ""
    record: bool = True
    compose: bool = False  # the sim, the drivers and the policy in one process
    foxglove_port: int | None = None  # a live view node on ws://127.0.0.1:PORT
    driver_parameters: str = ""  # a ROS parameters YAML for the drivers (--params-file)
    study: bool = False  # a study graph: episodes from multicam_bringup.studies.warm_graph

    @property
    def until_stopped(self) -> bool:
        """``frames = 0``: a realtime run that goes on until Ctrl-C / SIGTERM."""
        return self.frames == 0

    def __post_init__(self) -> None:
        checks = (
            ("algorithm", self.algorithm in ALGORITHMS, f"one of {', '.join(ALGORITHMS)}"),
            ("mode", self.mode in MODES, f"one of {', '.join(MODES)}"),
            (
                "driver_backend",
                self.driver_backend in DRIVER_BACKENDS,
                f"one of {', '.join(DRIVER_BACKENDS)}",
            ),
            ("seed", 0 <= self.seed < 2**31, "an integer in [0, 2^31)"),
            (
                "frames",
                self.frames == 0 or 2 <= self.frames <= 10_000_000,
                "an integer in [2, 10^7], or 0 (realtime: until Ctrl-C / SIGTERM)",
            ),
            (
                "foxglove_port",
                self.foxglove_port is None or 1 <= self.foxglove_port <= 65535,
                "a TCP port in [1, 65535]",
            ),
        )
        for name, ok, expected in checks:
            if not ok:
                raise GraphOptionsError(f"{name}={getattr(self, name)!r} must be {expected}")
        if self.frames == 0 and self.mode != "realtime":
            raise GraphOptionsError("frames=0 (run until stopped) needs mode realtime")
        object.__setattr__(self, "out_dir", Path(self.out_dir))

    @property
    def bag_dir(self) -> Path:
        return self.out_dir / "bag"

    @property
    def metrics_path(self) -> Path:
        return self.out_dir / "metrics.json"

    @property
    def sim_stats_path(self) -> Path:
        return self.out_dir / "sim_stats.json"

    @property
    def log_dir(self) -> Path:
        return self.out_dir / "logs"

    def replace(self, **changes: object) -> RunOptions:
        return replace(self, **changes)


def subscriber_counts(options: RunOptions) -> dict[str, int]:
    """Matched subscribers each observation topic of the sim gets in this graph."""
    # The recorder and, with --foxglove, the live view read every observation.
    readers = int(options.record) + int(options.foxglove_port is not None)
    counts = dict.fromkeys(OBSERVATION_TOPICS, readers)
    for topic in (topics.TISSUE_POINTS, topics.CAMERA_POSES):  # the metrics node
        counts[topic] += 1
    for topic in topics.NEEDED_TOPICS[OBSERVATION_KIND[options.algorithm]]:  # the policy
        counts[topic] += 1
    return {topic: count for topic, count in counts.items() if count}


def _node(name: str, package: str, executable: str, parameters: dict, **flags: object) -> NodeSpec:
    return NodeSpec(name, package, executable, f"{package}.nodes.{executable}", parameters, **flags)


def graph_nodes(options: RunOptions) -> list[NodeSpec]:
    """The node processes of a run, in start order: the sim first (its start-up is the
    longest, and it waits for every reader before frame 0), then the readers."""
    scene = {"mode": options.mode, "config_file": options.config_file}
    # The start handshake: every reader of a command / position must match first.
    readers = len(topics.CAMERA_IDS) + int(options.record)
    sim = {
        **scene,
        "seed": options.seed,
        "frames": options.frames,
        "algorithm": options.algorithm,
        "wait_for_subscribers": [f"{t}={n}" for t, n in subscriber_counts(options).items()],
        "stats_path": str(options.sim_stats_path),
    }
    nodes = [
        _node(
            "sim_node",
            "multicam_sim",
            "sim_node",
            sim,
            ends_episode=True,
            shm_segment_mb=LARGE_SEGMENT_MB,
        )
    ]
    if options.record:
        # It closes its bag and exits once episode/done is in and the graph went quiet; a
        # bridge run also records the setpoints and feedback (the audit trail).
        recorder = {
            "mode": options.mode,
            "output": str(options.bag_dir),
            "linger_s": RECORDER_LINGER_S,
            "record_bridge": options.driver_backend == "bridge",
            "observation_source": SIM_NODE,
            "command_source": POLICY_NODE,
        }
        nodes.append(
            _node(
                "recorder",
                "multicam_metrics",
                "recorder",
                recorder,
                ends_episode=True,
                stop_last=True,
            )
        )
    metrics = {
        **scene,
        "frames": options.frames,
        "summary_path": str(options.metrics_path),
        "exit_when_done": True,
        "wait_for_subscribers": int(options.record),
        "observation_source": SIM_NODE,
    }
    nodes.append(
        _node("metrics_node", "multicam_metrics", "metrics_node", metrics, ends_episode=True)
    )
    for camera_id, name in zip(topics.CAMERA_IDS, DRIVER_NAMES, strict=True):
        # The drivers obey the graph's policy only (docs/safety.md) and wait, unconfigured,
        # for the lifecycle manager to take them through configure and activate.
        driver = {
            **scene,
            "camera_id": camera_id,
            "backend": options.driver_backend,
            "wait_for_subscribers": readers,
            "command_source": POLICY_NODE,
            "autostart": False,
        }
        nodes.append(
            _node(
                name,
                "multicam_sim",
                "magnet_driver_node",
                driver,
                params_file=options.driver_parameters,
            )
        )
    managed = [f"{topics.NAMESPACE}/{name}" for name in DRIVER_NAMES]
    nodes.append(
        _node("lifecycle_manager", "multicam_sim", "lifecycle_manager", {"node_names": managed})
    )
    policy = {
        **scene,
        "algorithm": options.algorithm,
        "seed": options.seed,
        "checkpoint": options.checkpoint,
        "planner_settings": options.planner_settings,
        "wait_for_subscribers": readers,
        "observation_source": SIM_NODE,
    }
    nodes.append(_node("policy_node", "multicam_policy", "policy_node", policy))
    if options.foxglove_port is not None:
        view = {"mode": options.mode, "port": options.foxglove_port}
        nodes.append(_node("live_view", "multicam_metrics", "live_view", view))
    if options.study:  # each episode's settings come from the study controller
        nodes = [
            replace(node, parameters={**node.parameters, "study": True})
            if node.name in STUDY_FOLLOWERS
            else node
            for node in nodes
        ]
    if options.compose:
        return compose_core(nodes)
    return nodes


STUDY_FOLLOWERS = ("sim_node", "policy_node", "metrics_node", "recorder", *DRIVER_NAMES)
COMPOSED = ("sim_node", "magnet_driver_1", "magnet_driver_2", "magnet_driver_3", "policy_node")


def compose_core(nodes: list[NodeSpec]) -> list[NodeSpec]:
    """The lockstep loop's nodes (sim, drivers, policy) as one container process, ``core``;
    the recorder, the metrics node and the lifecycle manager, off that loop, stay processes
    of their own."""
    members = tuple(node for node in nodes if node.name in COMPOSED)
    core = NodeSpec(
        "core",
        "multicam_bringup",
        "container",
        "multicam_bringup.container",
        ends_episode=True,
        members=members,
        shm_segment_mb=LARGE_SEGMENT_MB,
    )
    return [core, *(node for node in nodes if node.name not in COMPOSED)]
