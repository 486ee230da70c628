"""The graph fault suite: faults inside the graph and in what it writes (docs/safety.md).

Every case runs the real ``multicam run`` (every node its own process, DDS on localhost)
or reads a real graph bag back: a node paused with SIGSTOP in a realtime run, a foreign
publisher on the graph's topics, a full disk, a killed driver, damaged and truncated
bags, and the errors a user meets before the graph starts. Each test prints the row it
measured (``pytest -s``); the table in docs/safety.md holds those rows.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import psutil
import pytest

from multicam_bringup import cli
from multicam_common import topics
from multicam_metrics import bags
from multicam_metrics.bags.info import describe_bag

from helpers.commands import MULTICAM, multicam_run_argv
from helpers.driver_probe import node_env
from helpers.graph_faults import (
    CONFIG,
    FPS,
    Intruder,
    finish,
    obedience,
    pause,
    start_run,
)
from helpers.processes import node_process_of, wait_for_frames

PAUSE_S = 5.0
# 14 s: the pause starts near frame 100 and ends about 150 frames later; 4 s remain after it
# (obeyed again within 1 s is asserted)
REALTIME_FRAMES = "420"
PAUSED = {  # the node paused, and how to find its process
    "policy": "multicam_policy.nodes.policy_node",
    "driver": "__node:=magnet_driver_2",
    "sim": "multicam_sim.nodes.sim_node",
}


def leftovers(folder: Path) -> list[Path]:
    """Empty files and temporaries (``.partial``) under ``folder``."""
    files = [path for path in folder.rglob("*") if path.is_file()]
    return [path for path in files if path.stat().st_size == 0 or path.suffix == ".partial"]


def tracebacks(folder: Path) -> list[str]:
    """The logs under ``folder`` that hold a traceback or a FATAL line."""
    texts = {path.name: path.read_text(errors="replace") for path in folder.rglob("*.log")}
    return [name for name, text in texts.items() if "Traceback" in text or "[FATAL]" in text]


@pytest.mark.realtime
@pytest.mark.parametrize("paused", list(PAUSED))
def test_a_paused_node_is_obeyed_again_within_a_second_at_the_speed_limit(
    paused: str, ros_domain_id: int, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    run = start_run(out, ros_domain_id, mode="realtime", frames=REALTIME_FRAMES)
    node = node_process_of(run, PAUSED[paused])
    wait_for_frames(out / "bag", 100, run)
    stopped, resumed = pause(node, PAUSE_S)
    assert finish(run) == 0, out.with_suffix(".log").read_text()[-2000:]
    seen = obedience(out / "bag")
    resume_frame = seen.frame_at(resumed)
    first = seen.first_obeyed(resume_frame)
    health = json.loads((out / "summary.json").read_text())["health"]
    after = seen.obeyed[seen.frames[:-1] >= resume_frame]
    print(
        f"| SIGSTOP {paused} {PAUSE_S:g} s (frames {seen.frame_at(stopped)}-{resume_frame}) "
        f"| obeyed again {first - resume_frame} frames after SIGCONT; {after.mean():.0%} of "
        f"the frames after | driver step {seen.driver_step_mm:.6f} mm, rendered "
        f"{seen.max_rendered_step_mm:.3f} mm | {json.dumps(health['held_frames_by_reason'])},"
        f" stalled {health['stalled_frames']}, flagged {health['flagged']} |"
    )
    assert first is not None and first - resume_frame <= FPS  # within 1 s of SIGCONT
    assert seen.driver_step_mm <= CONFIG.max_step_mm + 1e-6  # every answer at the limit
    # The rendered cameras never jump: every rendered pose is one its driver reported, and a
    # larger step in one frame is a late answer caught up, never faster than the driver.
    sources = seen.render_sources()
    assert (sources >= 0).all(), np.argwhere(sources < 0)[:5]
    assert seen.max_rendered_speed_mm(sources) <= CONFIG.max_step_mm + 1e-6
    if paused == "policy":
        assert health["flagged"] and health["held_frames_by_reason"]["watchdog"] >= FPS
        assert health["stalled_frames"] >= 3 * FPS
    if paused == "driver":  # it cannot say so itself: a stall of late positions
        assert health["flagged"] and health["stalled_frames"] >= 3 * FPS
    assert tracebacks(out) == []


@pytest.mark.parametrize("mode", ["lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_a_foreign_publisher_costs_a_run_nothing_and_is_counted(
    mode: str, ros_domain_id: int, tmp_path: Path
) -> None:
    frames = 300
    out = tmp_path / "run"
    intruder = Intruder(ros_domain_id, mode)
    try:
        run = start_run(out, ros_domain_id, mode=mode, frames=frames)
        status = finish(run)
    finally:
        intruder.close()
    assert status == 0, out.with_suffix(".log").read_text()[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    by_nodes = summary["health"]["rejected_by_nodes"]
    sent = intruder.sent[topics.TISSUE_POINTS]
    print(
        f"| foreign publisher ({mode}, {frames} frames) | sent {sent} clouds and "
        f"{intruder.sent[topics.STATE_IMAGE]} images | {json.dumps(by_nodes)} |"
    )
    # It was there for a good part of the run: two clouds a frame from when its discovery
    # of /clock completed (144 of 400 possible in a 200-frame lockstep run on a busy VM).
    assert sent >= frames // 2
    cloud, image = (
        f"{t.strip('/').replace('/', '_')}_foreign_source"
        for t in (topics.TISSUE_POINTS, topics.STATE_IMAGE)
    )
    assert by_nodes["/multicam/recorder"][cloud] >= sent // 2
    assert by_nodes["/multicam/metrics_node"][cloud] >= sent // 2
    assert by_nodes["/multicam/policy_node"][image] >= 1
    with bags.BagReader(out / "bag") as bag:  # the bag holds the graph's messages only
        assert bag.topics[topics.TISSUE_POINTS].message_count <= frames
    assert summary["health"]["rejected_messages"] == {}
    if mode == "lockstep":
        episode = tmp_path / "episode.json"
        assert (
            cli.main(
                [
                    "episode",
                    "--algorithm",
                    "random",
                    "--frames",
                    str(frames),
                    "--quiet",
                    "--json",
                    str(episode),
                ]
            )
            == 0
        )
        alone = json.loads(episode.read_text())
        assert {k: summary[k] for k in ("frames", "visual", "motion", "comfort")} == {
            k: alone[k] for k in ("frames", "visual", "motion", "comfort")
        }


FULL_DISK_BYTES = 15 * 2**20


def test_a_full_disk_is_one_line_naming_the_disk_and_what_was_saved(
    ros_domain_id: int, tmp_path: Path
) -> None:
    """A 15 MB tmpfs as the disk (as root), or else a 15 MB file size limit set on the
    recorder alone (EFBIG, "file too large": a limit on every node would also refuse
    Fast DDS its shared-memory segments)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mount = ["mount", "-t", "tmpfs", "-o", f"size={FULL_DISK_BYTES}", "tmpfs", str(disk)]
    mounted = subprocess.run(mount, capture_output=True).returncode == 0
    expected = "no space left on device on the filesystem at" if mounted else "file too large"
    out = disk / "run"
    run = subprocess.Popen(
        [*MULTICAM, *multicam_run_argv(out, frames=300, domain_id=ros_domain_id)],
        env=node_env(ros_domain_id),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        if not mounted:
            recorder = node_process_of(run, "multicam_metrics.nodes.recorder")
            recorder.rlimit(psutil.RLIMIT_FSIZE, (FULL_DISK_BYTES, FULL_DISK_BYTES))
        _, stderr = run.communicate(timeout=600)
        said = [line for line in stderr.splitlines() if "ROS_DOMAIN_ID" not in line]
        print(
            f"| full disk ({'tmpfs' if mounted else 'RLIMIT_FSIZE'} 15 MB) | "
            f"exit {run.returncode}: {said} |"
        )
        assert run.returncode == 2 and len(said) == 1, stderr
        assert expected in said[0] and "keeps" in said[0] and "Traceback" not in stderr
        kept = int(said[0].split(" keeps ")[1].split()[0])
        assert kept >= 1 and bags.read_run(out / "bag").frames_present == kept
        run_info = json.loads((out / "run.json").read_text())
        assert run_info["status"] == "failed" and expected in run_info["error"]
        assert leftovers(out) == [] and tracebacks(out) == []
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGINT)
            run.wait(timeout=120)
        if mounted:
            subprocess.run(["umount", str(disk)], check=False)


def test_a_killed_driver_ends_the_run_naming_it_with_no_traceback(
    ros_domain_id: int, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    run = start_run(out, ros_domain_id, mode="realtime", frames=REALTIME_FRAMES)
    driver = node_process_of(run, PAUSED["driver"])
    wait_for_frames(out / "bag", 60, run)
    driver.send_signal(signal.SIGKILL)
    assert finish(run) == 2
    said = [
        line
        for line in out.with_suffix(".log").read_text().splitlines()
        if line.startswith("multicam run:") and "ROS_DOMAIN_ID" not in line
    ]
    assert len(said) == 1 and said[0].startswith(
        "multicam run: magnet_driver_2 was killed by SIGKILL"
    ), said
    run_info = json.loads((out / "run.json").read_text())
    assert run_info["status"] == "failed" and "magnet_driver_2" in run_info["error"]
    assert tracebacks(out) == []
    assert bags.read_run(out / "bag").frames_present >= 60


def damage(bag: Path, copy: Path, seed: int, places: int = 5, size: int = 64) -> list[int]:
    """``bag`` copied to ``copy`` with ``size`` random bytes at ``places`` random offsets."""
    shutil.copytree(bag, copy)
    mcap = next(copy.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    rng = np.random.default_rng(seed)
    offsets = sorted(int(o) for o in rng.integers(0, len(data) - size, places))
    for offset in offsets:
        data[offset : offset + size] = rng.bytes(size)
    mcap.write_bytes(bytes(data))
    return offsets


def test_five_of_five_damaged_bags_are_detected_and_a_truncated_one_recovered(
    graph_run_120: Path, tmp_path: Path, capsys
) -> None:
    good = bags.read_run(graph_run_120 / "bag")
    detected = []
    for seed in range(5):
        copy = tmp_path / f"damaged_{seed}"
        offsets = damage(graph_run_120 / "bag", copy, seed)
        try:
            record = bags.read_run(copy)
        except bags.BagError as error:  # a named error is a detection too
            detected.append((seed, offsets, f"error: {error.problem}"))
            continue
        named = [w for w in record.warnings if w.startswith((bags.DAMAGED, "frames lost"))]
        assert not record.complete and record.cut_short and named, record.warnings
        kept = record.frames_present
        np.testing.assert_array_equal(record.n_views, good.n_views[:kept])
        detected.append((seed, offsets, f"{kept} of 120 frames, {named[-1][:80]}"))
        assert cli.main(["bag", "info", str(copy)]) == 0
        assert "Closed:    NO: damaged" in capsys.readouterr().out
    print(
        "| 5 bags, 64 random bytes at 5 places each | "
        + "; ".join(f"{seed}: {what}" for seed, _, what in detected)
        + " |"
    )
    assert len(detected) == 5
    recovered = {}
    for keep in (True, False):
        copy = tmp_path / f"truncated_{keep}"
        shutil.copytree(graph_run_120 / "bag", copy)
        mcap = next(copy.glob("*.mcap"))
        mcap.write_bytes(mcap.read_bytes()[: int(0.9 * mcap.stat().st_size)])
        if not keep:
            (copy / "metadata.yaml").unlink()
        recovered[keep] = bags.read_run(copy)
    print(
        f"| 90 %-truncated bag | with metadata.yaml {recovered[True].frames_present}, "
        f"without {recovered[False].frames_present} of 120 frames |"
    )
    assert recovered[True].frames_present == recovered[False].frames_present >= 96  # 80 %
    np.testing.assert_array_equal(recovered[True].n_views, recovered[False].n_views)
    summary = describe_bag(tmp_path / "truncated_True")
    assert not summary.complete and summary.frames_readable == recovered[True].frames_present


def test_a_bad_output_folder_or_checkpoint_is_one_line_before_any_node_starts(
    tmp_path: Path, capsys
) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    cases = [
        (["--out", str(a_file)], f"{a_file} is a file, not a folder"),
        (["--out", str(a_file / "below")], f"{a_file} is a file, not a folder"),
        (
            ["--algorithm", "c3", "--checkpoint", str(a_file), "--out", str(tmp_path / "c3")],
            f"--checkpoint: {a_file} is not a readable checkpoint",
        ),
        (
            ["--algorithm", "random", "--checkpoint", str(a_file), "--out", str(tmp_path / "r")],
            "--checkpoint: algorithm random takes no checkpoint",
        ),
    ]
    read_only = tmp_path / "read_only"
    read_only.mkdir()
    mounted = (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(read_only)],
            capture_output=True,
        ).returncode
        == 0
    )
    if not mounted:
        read_only.chmod(0o555)
    why = "Read-only file system" if mounted else "Permission denied"
    cases.append(
        (
            ["--out", str(read_only / "out")],
            f"cannot write the output folder {read_only / 'out'}: {why}",
        )
    )
    try:
        for arguments, expected in cases:
            assert cli.main(["run", "--frames", "10", *arguments]) == 2, arguments
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and expected in err[0], (arguments, err)
        assert not (tmp_path / "c3").exists() and not (tmp_path / "r").exists()
        assert list(read_only.iterdir()) == []  # nothing left behind
    finally:
        if mounted:
            subprocess.run(["umount", str(read_only)], check=False)
        else:
            read_only.chmod(0o755)
    assert os.access(tmp_path, os.W_OK)
