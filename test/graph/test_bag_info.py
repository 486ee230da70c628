"""`multicam bag info` on real bags: a fresh graph run, and a run whose recorder was SIGKILLed."""

from __future__ import annotations

import json
import os
import signal
import subprocess

from multicam_bringup.cli import main
from multicam_common import topics
from multicam_common.ros.qos import GRAPH_TOPICS
from multicam_metrics import bags
from multicam_metrics.bags.info import describe_bag, format_qos

from helpers.commands import MULTICAM, multicam_run_argv
from helpers.driver_probe import node_env
from helpers.processes import child_naming, wait_for_frames

RECORDER_MODULE = "multicam_metrics.nodes.recorder"


def info_text(bag, capsys) -> str:
    assert main(["bag", "info", str(bag)]) == 0
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return captured.out


def topic_row(text: str, topic: str) -> list[str]:
    rows = [line.split() for line in text.splitlines() if line.split()[:1] == [topic]]
    assert len(rows) == 1, text
    return rows[0]


def test_info_of_a_fresh_120_frame_run_lists_every_topic_with_counts_and_qos(graph_run_120, capsys):
    bag = graph_run_120 / "bag"
    text = info_text(bag, capsys)
    cloud = topic_row(text, topics.TISSUE_POINTS)
    assert cloud[1:4] == ["sensor_msgs/msg/PointCloud2", "120", "reliable,"]
    assert " ".join(cloud[4:]) == "keep_all, volatile"
    assert " ".join(topic_row(text, topics.EPISODE_INFO)[2:]) == (
        "1 reliable, keep_last 1, transient_local"
    )
    assert "Closed:    yes" in text
    assert "algorithm random, seed 1000, frames 120, mode lockstep" in text
    assert "120 of 120 readable" in text
    assert "summary with chunk indexes" in text and "ros2msg schemas" in text

    # --json: the same facts, and they agree with the rosbags / mcap view of the bag.
    assert main(["bag", "info", str(bag), "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    counts = {t["name"]: t["count"] for t in document["topics"]}
    assert set(counts) == {spec.name for spec in GRAPH_TOPICS}
    assert counts[topics.TISSUE_POINTS] == counts[topics.CAMERA_POSES] == 120
    assert document["message_count"] == sum(counts.values())
    assert document["complete"] and document["indexed"] and document["warnings"] == []
    assert document["frames_readable"] == 120
    assert document["schema_encodings"] == ["ros2msg"] and document["chunks"] > 0
    with bags.BagReader(bag) as reader:
        assert document["start_ns"] == reader.start_ns and document["end_ns"] == reader.end_ns
        assert 0 < document["duration_s"] < 3600
        qos = reader.topics[topics.ESTOP].offered_qos[0]
    assert format_qos(qos) == "reliable, keep_last 1, transient_local"


def test_info_of_a_run_whose_recorder_was_sigkilled_says_not_closed_with_readable_frames(
    tmp_path, ros_domain_id, capsys
):
    out = tmp_path / "killed"
    command = [*MULTICAM, *multicam_run_argv(out, frames=1000, domain_id=ros_domain_id)]
    with (tmp_path / "run.log").open("w") as log:
        run = subprocess.Popen(
            command,
            env=node_env(ros_domain_id),
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        bag = out / "bag"
        wait_for_frames(bag, 30, run, log=tmp_path / "run.log")
        recorder = child_naming(run.pid, RECORDER_MODULE)
        assert recorder is not None
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=60)
        run.wait(timeout=240)  # the launcher sees the recorder die and stops the graph
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGINT)
            run.wait(timeout=120)

    assert not (bag / "metadata.yaml").exists()
    text = info_text(bag, capsys)
    assert "not closed" in text and "warning: bag was not closed" in text
    assert "no summary" in text
    readable = bags.read_run(bag).frames_present
    assert 30 <= readable < 1000
    assert f"{readable} of 1000 readable" in text
    summary = describe_bag(bag)
    assert summary.frames_readable == readable and not summary.complete
    assert topic_row(text, topics.TISSUE_POINTS)[2] == str(summary.to_json()["topics"][0]["count"])


def test_info_of_a_missing_bag_is_one_line_and_exit_2(tmp_path):
    result = subprocess.run(
        [*MULTICAM, "bag", "info", str(tmp_path / "none")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"multicam bag info: error: {tmp_path / 'none'}: no such bag directory"
    )


def test_info_says_the_health_of_a_run_and_that_a_fresh_bag_is_intact(graph_run_120, capsys):
    text = info_text(graph_run_120 / "bag", capsys)
    assert "Health:    ok: no camera held, nothing skipped" in text
    assert main(["bag", "info", str(graph_run_120 / "bag"), "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["damaged"] is False and document["health"]["flagged"] is False
    assert document["health"]["held_frames"] == 0
