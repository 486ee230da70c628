"""A warm study graph (``multicam compare``'s): many lockstep episodes through one started
graph, each with the bag and summary a fresh ``multicam run`` of it writes.

One graph runs jerk, q3d and random (seed 1000, 120 frames: the session's fresh
``graph_run_120``) one after another, so the policy changes what it observes and the
drivers start afresh twice before the episode that is compared byte for byte.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from multicam_bringup.commands.compare import plan_runs
from multicam_bringup.graph import RunOptions
from multicam_bringup.runs import write_results
from multicam_bringup.studies.graph_runs import WarmGraphExecutor, graph_run_task
from multicam_bringup.studies.warm_graph import StudyError, StudyGraph
from multicam_common import topics
from multicam_metrics.bags import BagReader, read_run
from multicam_policy.algorithms import make_policy
from multicam_policy.checkpoint import shipped_checkpoint_path
from multicam_sim.episode import run_episode

from helpers.domains import leased_domain

EPISODES = (("jerk", 1000, 60), ("q3d", 1001, 60), ("random", 1000, 120))
LEARNED = ("jerk", "q3d")
# Messages a run sends once per frame (or once): the same bytes in a warm and a fresh bag.
FRAME_TOPICS = (
    topics.TISSUE_POINTS,
    topics.STATE_IMAGE,
    topics.CAMERA_POSES,
    topics.TOOL_POSE,
    topics.REWARD,
    topics.CLOCK,
    topics.METRICS,
    topics.EPISODE_INFO,
    topics.EPISODE_DONE,
    topics.ESTOP,
    *(topics.camera_cmd(i) for i in topics.CAMERA_IDS),
)
# A driver repeats its frame 0 position until frame 0 comes (once a second): the same
# messages, some more than once.
POSITION_TOPICS = tuple(topics.magnet_position(i) for i in topics.CAMERA_IDS)


def options_of(out: Path, algorithm: str, seed: int, frames: int) -> RunOptions:
    checkpoint = str(shipped_checkpoint_path(algorithm)) if algorithm in LEARNED else ""
    return RunOptions(
        out / f"{algorithm}-seed{seed}",
        algorithm=algorithm,
        seed=seed,
        frames=frames,
        checkpoint=checkpoint,
    )


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """The out folder of one study graph that ran :data:`EPISODES`."""
    out = tmp_path_factory.mktemp("study")
    with leased_domain() as domain:
        first = options_of(out, *EPISODES[0])
        with StudyGraph(first, domain, out / "graph_logs") as graph:
            for episode in EPISODES:
                options = options_of(out, *episode)
                options.out_dir.mkdir()
                phases = graph.run_episode(options, timeout_s=300.0)
                write_results(options, {"phases_s": phases})
    return out


def raw_messages(bag: Path) -> dict[str, list[bytes]]:
    """Every message of the bag, serialised, by topic, in the order they were received."""
    found: dict[str, list[bytes]] = {}
    with BagReader(bag) as reader:
        for topic, _, _, raw in reader.raw_messages():
            found.setdefault(topic, []).append(raw)
    return found


def test_a_study_episode_s_bag_and_summary_are_those_of_a_fresh_run(study, graph_run_120):
    warm, fresh = study / "random-seed1000", graph_run_120
    assert json.loads((warm / "summary.json").read_text()) == json.loads(
        (fresh / "summary.json").read_text()
    )
    with BagReader(warm / "bag") as a, BagReader(fresh / "bag") as b:
        described = [
            {name: (info.type_name, info.offered_qos) for name, info in bag.topics.items()}
            for bag in (a, b)
        ]
    assert described[0] == described[1]
    ours, theirs = raw_messages(warm / "bag"), raw_messages(fresh / "bag")
    for topic in FRAME_TOPICS:  # the same bytes (stamps and all), once each, in order
        assert ours.get(topic, []) == theirs.get(topic, []), topic
    for topic in POSITION_TOPICS:
        assert set(ours[topic]) == set(theirs[topic]), topic
        assert len(set(ours[topic])) == 120 + 1  # frame 0, and the answer to each frame
    assert len(ours[topics.TISSUE_POINTS]) == 120


def test_every_study_episode_equals_its_in_process_episode(study):
    for algorithm, seed, frames in EPISODES:
        options = options_of(study, algorithm, seed, frames)
        policy = make_policy(algorithm, seed, checkpoint=options.checkpoint or None)
        expected = run_episode(policy, seed, frames)
        bag = read_run(options.bag_dir)
        assert (bag.algorithm, bag.seed, bag.frames_present, bag.complete) == (
            algorithm,
            seed,
            frames,
            True,
        )
        assert bag.warnings == []
        for name in ("camera_wall_mm", "n_views", "tool_weight", "reward"):
            np.testing.assert_array_equal(getattr(bag, name), getattr(expected, name), name)
        np.testing.assert_array_equal(bag.actions, expected.actions.astype(np.float64))
        metrics = json.loads(options.metrics_path.read_text())
        assert metrics["frames_received"] == frames
        stats = json.loads(options.sim_stats_path.read_text())
        assert stats["frames"] == frames and stats["dropped_position_frames"] == 0


def test_one_graph_ran_every_episode_and_each_one_started_afresh(study):
    logs = study / "graph_logs"
    sim = (logs / "sim_node.log").read_text()
    assert sim.count("frame 0 published") == len(EPISODES)
    assert sim.count("episode done") == len(EPISODES)
    policy = (logs / "policy_node.log").read_text()
    assert [f"policy {a} (seed {s})" in policy for a, s, _ in EPISODES] == [True] * 3
    for episode in EPISODES:  # the run's folder: what multicam run writes, but the logs
        written = {p.name for p in options_of(study, *episode).out_dir.iterdir()}
        assert written == {"bag", "summary.json", "metrics.json", "sim_stats.json", "run.json"}


def test_a_node_that_dies_fails_its_episode_and_the_next_runs_in_a_new_graph(tmp_path):
    runs = plan_runs(
        ["static", "c3", "random"],
        [1000],
        tmp_path,
        30,
        "lockstep",
        {"c3": tmp_path / "no_such_checkpoint.pt"},
    )
    tasks = [graph_run_task(run.name, run.options, None, 120.0, tmp_path / "logs") for run in runs]
    with WarmGraphExecutor(tmp_path / "graph_logs") as executor:
        outcomes = list(executor.map(tasks, "compare"))
    assert [outcome.task.name for outcome in outcomes] == [run.name for run in runs]
    first, failed, third = outcomes
    assert [outcome.failed for outcome in outcomes] == [False, True, False]
    assert failed.task.name == "c3-seed1000" and "policy_node exited with status" in failed.error
    assert "no_such_checkpoint.pt" in failed.error
    for outcome in (first, third):
        record = outcome.value
        assert record.complete and record.frames_present == 30 and outcome.seconds > 0
    graphs = sorted(p.name for p in (tmp_path / "graph_logs").iterdir())
    assert graphs == ["0-static-seed1000", "1-random-seed1000"]


def test_a_study_graph_is_lockstep_recorded_on_sim_drivers(tmp_path):
    for options in (
        RunOptions(tmp_path, mode="realtime"),
        RunOptions(tmp_path, record=False),
        RunOptions(tmp_path, driver_backend="bridge"),
    ):
        with pytest.raises(StudyError, match="recorded lockstep episodes on sim drivers"):
            StudyGraph(options, 0, tmp_path)
