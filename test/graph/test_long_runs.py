"""Runs past the test sequence: the scene goes on, `--frames` takes any length, `--frames 0`
runs until stopped, and the per-run state of the nodes stays flat."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from multicam_bringup import cli
from multicam_common import topics
from multicam_metrics.bags import BagReader, read_run
from multicam_metrics.config import MetricsConfig
from multicam_metrics.online import OnlineMetrics
from multicam_metrics.summary import SeriesRecorder, summarise
from multicam_policy.algorithms import make_policy
from multicam_sim.config import SceneConfig
from multicam_sim.episode import run_episode
from multicam_sim.scene import Scene
from multicam_sim.timing import LatencyHistogram

from helpers.commands import MULTICAM, graph_run, multicam_run_argv
from helpers.metrics_records import make_record

SEEDS = (1000, 3, 77)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_scene_goes_on_past_the_sequence_without_a_jump(seed):
    scene = Scene(SceneConfig(), seed)
    frames = [scene.frame(index) for index in range(900, 1100)]
    tips = np.array([frame.tool_tip_mm for frame in frames])
    surfaces = np.array([frame.points_mm[..., 2] for frame in frames])
    tip_steps = np.linalg.norm(np.diff(tips, axis=0), axis=1)
    surface_steps = np.abs(np.diff(surfaces, axis=0)).max(axis=(1, 2))
    at_end = 99  # the step from frame 999 to frame 1000
    assert tip_steps[at_end] <= 1.5 * tip_steps[:at_end].max()
    assert surface_steps[at_end] <= 1.5 * surface_steps[:at_end].max()
    assert tip_steps[at_end] > 0  # the tool still moves


def test_past_the_sequence_the_tool_keeps_palpating_inside_its_travel():
    config = SceneConfig()
    scene = Scene(config, 1000)
    later = [scene.frame(index) for index in range(1000, 6000, 3)]
    tips = np.array([frame.tool_tip_mm for frame in later])
    half_x = (config.grid_cols - 1) / 2 * config.pitch_mm
    assert np.all(np.abs(tips[:, 0]) <= half_x)
    assert tips[:, 0].max() - tips[:, 0].min() > 0.5 * np.ptp(config.tool_x_travel_mm)
    indented = [frame.indentation_mm > 0 for frame in later]
    assert 0.05 < np.mean(indented) < 0.9  # presses come and go


def test_frames_past_the_sequence_are_a_function_of_the_index_alone():
    first, second = Scene(SceneConfig(), 5), Scene(SceneConfig(), 5)
    inside = first.frame(500).points_mm.copy()
    late = first.frame(4000)
    np.testing.assert_array_equal(first.frame(500).points_mm, inside)
    np.testing.assert_array_equal(second.frame(2500).tool_tip_mm, first.frame(2500).tool_tip_mm)
    np.testing.assert_array_equal(second.frame(4000).points_mm, late.points_mm)


def test_an_in_process_episode_runs_past_the_sequence():
    config = SceneConfig(frames=40)
    record = run_episode(make_policy("random", 1000), 1000, 90, config=config)
    assert record.frames_present == record.frames_requested == 90
    assert np.abs(np.diff(record.camera_wall_mm[40:], axis=0)).sum() > 0


def test_a_warmed_up_simulation_runs_as_a_fresh_one():
    """``warm_up`` (the sim node's, before the graph is ready) leaves no trace: frame 0 and
    the steps after it equal those of a simulation that was never warmed up (jerk: its
    motion history too)."""
    from multicam_sim.simulation import Simulation

    plain = Simulation(SceneConfig(), 9, motion_penalty=True)
    warm = Simulation(SceneConfig(), 9, motion_penalty=True)
    a, b = plain.reset(), warm.warm_up()
    rng = np.random.default_rng(2)
    for _ in range(8):
        assert a.index == b.index and a.reward == b.reward
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.camera_wall_mm, b.camera_wall_mm)
        target = a.camera_wall_mm + rng.integers(-1, 2, size=(3, 2))
        a, b = plain.step_to(target), warm.step_to(target)


def test_prefetching_the_next_scene_frame_changes_nothing():
    from multicam_sim.simulation import Simulation

    plain, ahead = Simulation(SceneConfig(), 9), Simulation(SceneConfig(), 9)
    plain.reset(), ahead.reset()
    rng = np.random.default_rng(1)
    for _ in range(12):
        target = plain.frame.camera_wall_mm + rng.integers(-1, 2, size=(3, 2))
        ahead.prefetch()
        a, b = plain.step_to(target), ahead.step_to(target)
        assert a.index == b.index and a.reward == b.reward
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.tissue_points_mm, b.tissue_points_mm)


def test_latency_histogram_percentiles_match_numpy_to_a_bin():
    rng = np.random.default_rng(0)
    seconds = rng.gamma(4.0, 0.004, size=5000)
    histogram = LatencyHistogram()
    for value in seconds:
        histogram.add(value)
    summary = histogram.summary()
    p50, p99 = np.percentile(seconds * 1000.0, [50, 99])
    assert summary["count"] == 5000
    assert abs(summary["p50"] - p50) <= histogram.bin_ms
    assert abs(summary["p99"] - p99) <= histogram.bin_ms
    assert summary["max"] == pytest.approx(1000.0 * seconds.max())
    assert LatencyHistogram().summary() == {"count": 0}


@pytest.mark.parametrize("config", [MetricsConfig(), MetricsConfig(sparc_window_s=1.0)])
def test_series_recorder_summary_equals_the_record_summary_exactly(config):
    record = make_record("random", 4, 120)
    online, series = OnlineMetrics(config), SeriesRecorder(config, capacity=7)  # grows
    for frame in range(120):
        wall = record.camera_wall_mm[frame]
        values = online.update(record.n_views[frame], record.tool_weight[frame], wall / 1000.0)
        series.add(values, wall)
    assert series.summarise() == summarise(record, config=config)


def test_bad_frames_are_refused_before_any_node_starts(tmp_path, capsys):
    for frames, expected in (("1", "frames=1"), ("-4", "frames=-4"), ("0", "needs mode realtime")):
        out = tmp_path / f"run{frames}"
        assert cli.main(["run", "--frames", frames, "--out", str(out)]) == 2
        assert expected in capsys.readouterr().err
        assert not (out / "logs").exists()  # no node was started


def test_lockstep_graph_past_the_sequence_equals_the_in_process_episode(tmp_path):
    (tmp_path / "short.yaml").write_text("frames: 40\n")  # a 40-frame sequence, run for 70
    out = tmp_path / "run"
    graph_run(out, frames=70, config=tmp_path / "short.yaml")
    bag = read_run(out / "bag")
    record = run_episode(make_policy("random", 1000), 1000, 70, config=SceneConfig(frames=40))
    assert bag.complete and bag.frames_present == 70
    np.testing.assert_array_equal(bag.camera_wall_mm, record.camera_wall_mm)
    np.testing.assert_array_equal(bag.n_views, record.n_views)
    np.testing.assert_array_equal(bag.reward, record.reward)


def test_realtime_frames_0_runs_until_sigint_and_leaves_a_closed_bag(tmp_path):
    out = tmp_path / "run"
    command = [*MULTICAM, *multicam_run_argv(out, mode="realtime", frames=0)]
    # As a terminal does it: the command leads its own process group, SIGINT at its default.
    run = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
    )
    deadline = time.monotonic() + 120
    while sum(p.stat().st_size for p in (out / "bag").glob("*.mcap")) < 20_000_000:
        assert run.poll() is None, run.communicate()[0]
        assert time.monotonic() < deadline, "no frames reached the bag"
        time.sleep(0.2)
    os.killpg(run.pid, signal.SIGINT)
    output, _ = run.communicate(timeout=120)
    assert run.returncode == 0, output
    assert "running until Ctrl-C" in output and "stopped after" in output
    with BagReader(out / "bag") as bag:
        assert bag.complete  # closed: summary and metadata written
        clouds = bag.topics[topics.TISSUE_POINTS].message_count
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] > 30 and summary["frames"] <= clouds
    assert f"stopped after {summary['frames']} frames" in output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames_received"] > 30
