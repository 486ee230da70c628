"""``--ray``: compare, sweep and select as Ray tasks against a Ray head on 127.0.0.1.

The head is a real ``ray start --head --block`` of this machine, on loopback only, with
its own temp dir and free ports; it is stopped (its session's processes signalled by id)
when the module ends. Compare runs go through the real graph.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest

from multicam_bringup import cli
from multicam_policy.checkpoint import shipped_checkpoint_path

from helpers.commands import ANY_SMOOTH_CANDIDATE, MULTICAM, compare_argv
from helpers.processes import (
    processes_in_session,
    processes_naming,
    wait_until_gone,
    wait_until_recorded,
)

RAY = Path(sys.executable).with_name("ray")
CPUS = 2
FRAMES = 100
ALGORITHMS = ("static", "random")
SEEDS = ("1000", "1001")


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head():
    """``host:port`` of a Ray head on 127.0.0.1 (stopped when the module ends)."""
    temp_dir = tempfile.mkdtemp(prefix="ray-")  # short: Ray's socket paths have a limit
    port = _free_port()
    env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
    # Ray 2.61 starts a head only once an authentication token exists (~/.ray/auth_token;
    # `ray.init()` of --ray local makes one too): on a new machine this is the first.
    subprocess.run(
        [str(RAY), "get-auth-token", "--generate"],
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    argv = [
        str(RAY),
        "start",
        "--head",
        "--block",
        "--node-ip-address=127.0.0.1",
        f"--port={port}",
        f"--dashboard-agent-listen-port={_free_port()}",
        f"--num-cpus={CPUS}",
        "--include-dashboard=false",
        "--disable-usage-stats",
        f"--temp-dir={temp_dir}",
    ]
    log = open(Path(temp_dir) / "head.log", "wb")
    head = subprocess.Popen(
        argv, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
    )
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 180.0
        while b"--block" not in (Path(temp_dir) / "head.log").read_bytes():
            assert head.poll() is None, (Path(temp_dir) / "head.log").read_text()[-3000:]
            assert time.monotonic() < deadline, "the Ray head did not start"
            time.sleep(0.5)
        yield {"address": address, "sid": head.pid}
    finally:
        head.send_signal(signal.SIGTERM)  # `ray start --block` stops what it started
        try:
            head.wait(60)
        except subprocess.TimeoutExpired:
            head.kill()
        deadline = time.monotonic() + 30.0
        while processes_in_session(head.pid) and time.monotonic() < deadline:
            time.sleep(0.5)
        for process in processes_in_session(head.pid):  # only what this head started
            process.kill()
        log.close()
    assert not processes_in_session(head.pid), "Ray processes outlived the head"


def _compare(out: Path, *extra: str, frames: int = FRAMES) -> int:
    argv = compare_argv(out, ALGORITHMS, *extra, seeds=SEEDS, frames=frames, no_figures=True)
    return cli.main(argv)


def _without_sources(document):
    if isinstance(document, dict):
        return {k: _without_sources(v) for k, v in document.items() if k != "source"}
    if isinstance(document, list):
        return [_without_sources(v) for v in document]
    return document


def test_compare_on_ray_writes_the_same_table_as_without(ray_head, tmp_path, ros_domain_id, capsys):
    plain, on_ray = tmp_path / "plain", tmp_path / "ray"
    assert _compare(plain, "--domain-id", str(ros_domain_id)) == 0, capsys.readouterr().err[-3000:]
    assert _compare(on_ray, "--ray", ray_head["address"]) == 0, capsys.readouterr().err[-3000:]
    err = capsys.readouterr().err
    assert "running" in err and "failed 0" in err  # the study's one bar
    expected = json.loads((plain / "table.json").read_text())
    got = json.loads((on_ray / "table.json").read_text())
    assert got["rows"] and _without_sources(got) == _without_sources(expected)
    assert {run["source"] for run in got["runs"]} == {
        str(on_ray / "runs" / f"{a}-seed{s}" / "bag") for a in ALGORITHMS for s in SEEDS
    }
    # every run leased a domain of its own on the worker, none the one the plain runs had
    domains = [
        json.loads((on_ray / "runs" / f"{a}-seed{s}" / "run.json").read_text())["domain_id"]
        for a in ALGORITHMS
        for s in SEEDS
    ]
    assert len(set(domains)) >= 2 and ros_domain_id not in domains
    assert "bag_locations" not in json.loads((on_ray / "compare.json").read_text())

    # resume and the settings check are compare's own: nothing to run, then a refusal
    assert _compare(on_ray, "--ray", ray_head["address"]) == 0
    assert "4 runs, 4 finished before (skipped), 0 to run" in capsys.readouterr().err
    assert _compare(on_ray, "--ray", ray_head["address"], frames=80) == 2
    assert "frames: recorded 100, now 80" in capsys.readouterr().err


def test_the_ray_head_listens_on_loopback_only(ray_head):
    listening = []
    for process in processes_in_session(ray_head["sid"]):
        try:
            connections = process.net_connections(kind="inet")
        except psutil.Error:
            continue
        listening += [
            (process.name(), c.laddr.ip)
            for c in connections
            if c.status == psutil.CONN_LISTEN or not c.raddr
        ]
    assert listening, "no Ray server found"
    assert {ip.removeprefix("::ffff:") for _, ip in listening} == {"127.0.0.1"}, listening


def _compare_argv(out: Path, frames: int, address: str) -> list[str]:
    """A static seed-1000 compare on Ray as its own process."""
    words = compare_argv(out, ["static"], seeds=["1000"], frames=frames, no_figures=True)
    return [*MULTICAM, *words, "--ray", address]


@contextlib.contextmanager
def _started_graph(argv: list[str], out: Path):
    """The command's process, once its graph has recorded a few frames."""
    mcap = out / "runs" / "static-seed1000" / "bag" / "bag.mcap"
    with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        wait_until_recorded(mcap, proc, timeout_s=180.0)
        assert processes_naming(str(out / "runs")), "the graph never started"
        yield proc


def test_a_killed_task_is_reported_and_run_again_by_the_same_command(ray_head, tmp_path):
    out = tmp_path / "out"
    argv = _compare_argv(out, 300, ray_head["address"])
    with _started_graph(argv, out) as proc:
        nodes = processes_naming(str(out / "runs"))
        assert nodes, "the graph never started"
        worker = nodes[0].parent()  # the Ray worker that runs the launcher
        assert os.getsid(worker.pid) == ray_head["sid"]
        worker.kill()
        _, err = proc.communicate(timeout=120)
    err = err.decode()
    assert proc.returncode == 2, err[-3000:]
    assert "FAILED static-seed1000" in err and "1 of 1 runs failed" in err
    assert str(out / "ray_logs" / "static-seed1000.log") in err
    assert not wait_until_gone(str(out / "runs")), "graph nodes outlived their worker"

    again = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "1 runs, 0 finished before (skipped), 1 to run" in again.stderr
    summary = json.loads((out / "runs" / "static-seed1000" / "summary.json").read_text())
    assert summary["frames"] == 300


def test_ctrl_c_on_ray_stops_the_graph_and_the_same_command_resumes(ray_head, tmp_path):
    out = tmp_path / "out"
    with _started_graph(_compare_argv(out, 1000, ray_head["address"]), out) as proc:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    err = err.decode()
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted; the running graph was shut down" in err
    assert not wait_until_gone(str(out / "runs")), "graph nodes outlived Ctrl-C"
    assert not (out / "table.json").exists()
    from multicam_bringup.commands.compare import plan_runs
    from multicam_bringup.studies.graph_runs import finished_record

    (run,) = plan_runs(["static"], [1000], out, 1000, "lockstep", {})
    assert finished_record(run.options) is None  # the interrupted run is not counted


def test_sweep_and_select_on_ray_give_the_numbers_of_the_sequential_loop(
    ray_head, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)  # relative paths mean the driver's folder on the workers too
    c3, jerk = shipped_checkpoint_path("c3"), shipped_checkpoint_path("jerk")
    sweep = ["sweep", str(c3), str(jerk), "--seeds", "900", "901", "--frames", "24", "--quiet"]
    assert cli.main([*sweep, "--out", str(tmp_path / "s1")]) == 0
    assert cli.main([*sweep, "--out", "s2", "--ray", ray_head["address"]]) == 0
    first, second = (json.loads((tmp_path / s / "sweep.json").read_text()) for s in ("s1", "s2"))
    assert len(second["points"]) == 2 and second == first
    assert sorted(p.name for p in (tmp_path / "s2" / "ray_logs").iterdir()) == sorted(
        f"{m}-seed{s}.log" for m in ("c3", "kappa5") for s in (900, 901)
    )

    select = [
        "select",
        "jerk",
        str(jerk),
        "--rule",
        "smooth",
        "--seeds",
        "902",
        "2005",
        "--frames",
        "40",
        "--quiet",
        *ANY_SMOOTH_CANDIDATE,
    ]
    assert cli.main([*select, "--json", str(tmp_path / "r1.json")]) == 0
    assert (
        cli.main([*select, "--json", str(tmp_path / "r2.json"), "--ray", ray_head["address"]]) == 0
    )
    first, second = (json.loads((tmp_path / f"r{i}.json").read_text()) for i in (1, 2))
    assert second == first and second["jerk_reference_M_J"] > 0


def test_ray_options_are_checked_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "out"
    assert _compare(out, "--ray", "local", "--domain-id", "7") == 2
    assert "--domain-id 7 with --ray" in capsys.readouterr().err
    assert not out.exists()


def test_without_ray_installed_the_message_names_what_to_install(tmp_path):
    # `import ray` fails as it does where the extra is not installed
    argv = ["compare", "--algorithms", "static", "--out", str(tmp_path / "o"), "--ray", "local"]
    code = (
        "import sys; sys.modules['ray'] = None; from multicam_bringup import cli; "
        f"sys.exit(cli.main({argv!r}))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 2
    assert "--ray needs the ray package" in result.stderr and "ray==" in result.stderr
    assert "requirements-ray.txt" in result.stderr
    assert not (tmp_path / "o").exists()


def test_the_multicam_command_never_imports_ray_without_ray():
    code = (
        "import sys; from multicam_bringup import cli; cli.build_parser(); "
        "print('ray' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.strip() == "False", result.stderr
