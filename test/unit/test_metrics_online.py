"""OnlineMetrics (the metrics node's core) equals the offline series frame for frame."""

from __future__ import annotations

import numpy as np
import pytest

from multicam_common.record import RunRecord
from multicam_metrics.config import MetricsConfig
from multicam_metrics.errors import MetricsError
from multicam_metrics.motion_quality import camera_moves_mm, sweeping
from multicam_metrics.online import METRIC_NAMES, OnlineMetrics
from multicam_metrics.summary import run_series, summarise

from helpers.metrics_records import make_record, same_value

FRAMES = 90


def random_record(seed: int, frames: int = FRAMES) -> RunRecord:
    return make_record("random", seed, frames)


def test_metric_names_are_stable():
    assert METRIC_NAMES == (
        "M_V",
        "M_R",
        "M_TR",
        "M_AR",
        "M_J_camera1",
        "M_J_camera2",
        "M_J_camera3",
        "M_J_all",
        "M_S_camera1",
        "M_S_camera2",
        "M_S_camera3",
        "M_S_all",
        "reversals_per_s_camera1",
        "reversals_per_s_camera2",
        "reversals_per_s_camera3",
        "reversals_per_s_all",
        "path_efficiency_camera1",
        "path_efficiency_camera2",
        "path_efficiency_camera3",
        "path_efficiency_all",
    )


@pytest.mark.parametrize("config", [MetricsConfig(), MetricsConfig(sparc_window_s=1.0)])
def test_online_values_equal_the_offline_series_exactly(config):
    record = random_record(1)
    offline = run_series(record, config).per_frame()
    online = OnlineMetrics(config)
    for frame in range(FRAMES):
        values = online.update(
            record.n_views[frame], record.tool_weight[frame], record.camera_wall_mm[frame] / 1000.0
        )
        assert tuple(values) == METRIC_NAMES
        for name in METRIC_NAMES:
            assert same_value(values[name], offline[name][frame]), (name, frame)
    assert np.any(offline["M_S_all"] > 0) and np.any(offline["M_J_all"] > 0)


def test_a_rejected_frame_leaves_the_stream_unchanged():
    record = random_record(2, frames=8)
    clean, disturbed = OnlineMetrics(), OnlineMetrics()
    for frame in range(8):
        args = (
            record.n_views[frame],
            record.tool_weight[frame],
            record.camera_wall_mm[frame] / 1e3,
        )
        if frame == 4:
            with pytest.raises(MetricsError):
                disturbed.update(args[0], args[1].astype(np.float32), args[2])
            with pytest.raises(MetricsError):
                disturbed.update(args[0], args[1], np.full((3, 2), np.nan))
        disturbed_values, clean_values = disturbed.update(*args), clean.update(*args)
        assert tuple(disturbed_values) == tuple(clean_values)
        np.testing.assert_array_equal(list(disturbed_values.values()), list(clean_values.values()))


def test_summary_means_are_the_means_of_the_series():
    record = random_record(3)
    series = run_series(record).per_frame()
    summary = summarise(record)
    assert summary["frames"] == FRAMES
    for name in ("M_V", "M_R", "M_TR", "M_AR"):
        assert summary["visual"][name] == pytest.approx(np.mean(series[name]), rel=1e-12)
    for metric in ("M_J", "M_S"):
        for key in ("camera1", "camera2", "camera3", "all"):
            expected = np.mean(series[f"{metric}_{key}"])
            assert summary["motion"][metric][key] == pytest.approx(expected, rel=1e-12)
    assert summary["comfort"]["M_J"]["threshold_source"] == "run mean"
    assert summary["comfort"]["M_S"]["frames"] == FRAMES - 60


def test_summary_takes_one_threshold_or_one_per_metric():
    record = random_record(4)
    both = summarise(record, comfort_threshold=1e9)
    # Under any threshold, but a sweeping camera is never a comfortable view.
    swept = sweeping(camera_moves_mm(record.camera_wall_mm))[3:].all(axis=1)
    assert both["comfort"]["M_J"]["fraction_under_threshold"] == pytest.approx(1.0 - swept.mean())
    assert both["comfort"]["M_J"]["sweeping_fraction"] == list(
        sweeping(camera_moves_mm(record.camera_wall_mm))[3:].mean(axis=0)
    )
    assert both["comfort"]["M_S"]["threshold_source"] == "given"
    split = summarise(record, comfort_threshold={"M_S": 0.0})
    assert split["comfort"]["M_S"]["fraction_under_threshold"] == 0.0
    assert split["comfort"]["M_J"]["threshold_source"] == "run mean"


def test_summary_of_a_static_run_scores_zero_motion():
    record = random_record(5)
    record.camera_wall_mm = np.broadcast_to(record.camera_wall_mm[0], record.camera_wall_mm.shape)
    motion = summarise(record)["motion"]
    zeros = ("M_J", "M_S", "path_mm", "path_mm_after_frame_200", "moving_fraction")
    keys = ("camera1", "camera2", "camera3", "all")
    assert motion == {
        **{metric: dict.fromkeys(keys, 0.0) for metric in (*zeros, "reversals_per_s")},
        "path_efficiency": dict.fromkeys(keys),  # a still camera has none
    }


def test_a_malformed_record_names_the_problem():
    record = random_record(6, frames=5)
    record.tool_weight = record.tool_weight[:3]
    with pytest.raises(MetricsError, match=r"tool_weight \(3, "):
        summarise(record)
    record = random_record(6, frames=5)
    record.n_views = record.n_views[:4]
    with pytest.raises(MetricsError, match="frame counts differ"):
        summarise(record)
