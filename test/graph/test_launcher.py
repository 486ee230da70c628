"""The launcher: node processes, localhost DDS, ordered shutdown, nothing left behind."""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
import time
from importlib.util import find_spec
from pathlib import Path
from xml.etree import ElementTree

import psutil
import pytest

from multicam_bringup.graph import RunOptions, graph_nodes, subscriber_counts
from multicam_bringup.launcher import (
    FASTDDS_PROFILE,
    Launcher,
    LaunchError,
    NodeSpec,
    encode_parameter,
    graph_environment,
    lease_domain_id,
)
from multicam_common import topics
from multicam_metrics.bags import BagReader

from helpers.commands import MULTICAM, multicam_run_argv
from helpers.repo import ROOT

WAITING_SIM = NodeSpec(
    "sim_node",
    "multicam_sim",
    "sim_node",
    "multicam_sim.nodes.sim_node",
    {"start_timeout_s": 3600.0},
    ends_episode=True,
)


def alive(processes: list[psutil.Process]) -> list[psutil.Process]:
    """The processes still running (a zombie has exited)."""
    running = []
    for process in processes:
        try:
            if process.status() != psutil.STATUS_ZOMBIE:
                running.append(process)
        except psutil.NoSuchProcess:
            pass
    return running


def wait_until(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"gave up waiting for {what}")
        time.sleep(0.1)


def test_parameters_are_encoded_as_the_yaml_that_ros_args_parses():
    assert encode_parameter("static") == "static"
    assert encode_parameter("1000") == "'1000'"  # stays a string
    assert encode_parameter("") == "''"
    assert encode_parameter(1000) == "1000"
    assert encode_parameter(2.5) == "2.5"
    assert encode_parameter(True) == "true"
    assert encode_parameter(["/multicam/state/image=2", "/clock=1"]) == (
        "[/multicam/state/image=2, /clock=1]"
    )
    assert encode_parameter(Path("/tmp/a b")) == "/tmp/a b"
    spec = NodeSpec(
        "sim_node",
        "multicam_sim",
        "sim_node",
        "multicam_sim.nodes.sim_node",
        {"seed": 7, "mode": "realtime"},
    )
    assert spec.command("python")[2:] == [
        "multicam_sim.nodes.sim_node",
        "--ros-args",
        "-r",
        "__node:=sim_node",
        "-p",
        "seed:=7",
        "-p",
        "mode:=realtime",
    ]


def test_every_node_gets_localhost_discovery_and_the_run_domain():
    env = graph_environment(
        17,
        {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "PATH": "/bin", "ROS_STATIC_PEERS": "10.0.0.1"},
    )
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["ROS_DOMAIN_ID"] == "17"
    assert "ROS_STATIC_PEERS" not in env and env["PATH"] == "/bin"


def test_fast_dds_profile_keeps_udp_on_loopback_unless_the_user_brings_one(tmp_path):
    profile = ElementTree.fromstring(FASTDDS_PROFILE)
    namespace = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    addresses = [
        a.text for a in profile.iterfind(".//dds:interfaceWhiteList/dds:address", namespace)
    ]
    assert addresses == ["127.0.0.1"]
    assert profile.find(".//dds:useBuiltinTransports", namespace).text == "false"
    ours = graph_environment(5, {}, profile=tmp_path / "p.xml")
    assert ours["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(tmp_path / "p.xml")
    mine = tmp_path / "mine.xml"
    mine.write_text(FASTDDS_PROFILE)
    theirs = graph_environment(5, {"FASTRTPS_DEFAULT_PROFILES_FILE": str(mine)}, tmp_path)
    assert theirs["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(mine)
    # a profile named but not there is a clear error, not Fast DDS's defaults in silence
    with pytest.raises(LaunchError, match="/etc/mine.xml .* does not exist"):
        graph_environment(5, {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}, tmp_path)


def test_only_the_writers_of_clouds_get_the_large_shared_memory_segment(tmp_path):
    from multicam_bringup.launcher import LARGE_SEGMENT_MB, SMALL_SEGMENT_MB, fastdds_profile

    namespace = {"dds": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    for megabytes in (SMALL_SEGMENT_MB, LARGE_SEGMENT_MB):
        profile = ElementTree.fromstring(fastdds_profile(megabytes))
        size = int(profile.find(".//dds:segment_size", namespace).text)
        assert size == megabytes * 1024 * 1024
    for compose in (False, True):
        nodes = graph_nodes(RunOptions(tmp_path, compose=compose))
        large = {node.name for node in nodes if node.shm_segment_mb == LARGE_SEGMENT_MB}
        assert large == {"core" if compose else "sim_node"}


# A participant and a reliable writer made under the profile file named by the variable.
_PARTICIPANT = """
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("profile_check")
node.create_publisher(String, "profile_check", 10)
node.destroy_node()
rclpy.shutdown()
"""


def fast_dds_messages(profile: Path, domain_id: int) -> str:
    """What Fast DDS prints when a process makes a participant and a writer under
    ``profile`` (its XML parser's errors, if any)."""
    env = graph_environment(domain_id, profile=profile)
    command = [sys.executable, "-c", _PARTICIPANT]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    return done.stdout + done.stderr


def test_fast_dds_accepts_the_profile_and_would_say_if_it_did_not(tmp_path, ros_domain_id):
    """Fast DDS drops a whole profile file with one element it does not know, silently
    but for a line on stderr (a graph then runs on its defaults: 3 s heartbeats and
    discovery): the launcher's profiles parse, and a wrong element name is seen."""
    from multicam_bringup.launcher import LARGE_SEGMENT_MB, SMALL_SEGMENT_MB, fastdds_profile

    for megabytes in (SMALL_SEGMENT_MB, LARGE_SEGMENT_MB):
        profile = tmp_path / f"{megabytes}.xml"
        profile.write_text(fastdds_profile(megabytes))
        assert "XMLPARSER" not in fast_dds_messages(profile, ros_domain_id)
    wrong = tmp_path / "wrong.xml"
    wrong.write_text(FASTDDS_PROFILE.replace("heartbeatPeriod", "heartbeat_period"))
    assert "XMLPARSER" in fast_dds_messages(wrong, ros_domain_id)


def test_domain_leases_held_at_the_same_time_are_distinct():
    with lease_domain_id() as first, lease_domain_id() as second, lease_domain_id() as third:
        assert len({first, second, third}) == 3
    with lease_domain_id(first) as again:
        assert again == first


def test_subscriber_counts_follow_the_readers_of_each_topic(tmp_path):
    static = subscriber_counts(RunOptions(tmp_path, algorithm="static"))
    assert static[topics.STATE_IMAGE] == 2  # recorder + policy
    assert static[topics.TISSUE_POINTS] == 2  # recorder + metrics
    assert static[topics.TOOL_POSE] == 1 and static[topics.CLOCK] == 1
    keypoints = subscriber_counts(RunOptions(tmp_path, algorithm="q3d"))
    assert keypoints[topics.TISSUE_POINTS] == 3 and keypoints[topics.TOOL_POSE] == 2
    assert keypoints[topics.STATE_IMAGE] == 1  # the q3d policy does not look at the image
    unrecorded = subscriber_counts(RunOptions(tmp_path, algorithm="static", record=False))
    assert topics.CLOCK not in unrecorded and unrecorded[topics.STATE_IMAGE] == 1


def test_graph_nodes_are_installed_executables_and_importable_modules(tmp_path):
    nodes = graph_nodes(RunOptions(tmp_path, algorithm="random", driver_backend="bridge"))
    assert [n.name for n in nodes][0] == "sim_node"  # the sim, slowest to start, starts first
    assert {n.parameters.get("backend") for n in nodes if "driver" in n.name} == {"bridge"}
    for node in nodes:
        setup = (ROOT / "src" / node.package / "setup.py").read_text()
        assert f'"{node.executable} = {node.module}:main"' in setup, node.name
        assert find_spec(node.module) is not None, node.module


def test_launch_file_parses_and_builds_its_nodes_from_the_same_graph():
    source = (ROOT / "src/multicam_bringup/launch/multicam.launch.py").read_text()
    tree = ast.parse(source)
    functions = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions
    imported = {
        alias.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for alias in n.names
    }
    assert {"graph_nodes", "RunOptions", "Node", "LaunchDescription"} <= imported
    assert "launch/*.launch.py" in (ROOT / "src/multicam_bringup/setup.py").read_text()  # installed


def test_a_failing_node_is_named_and_the_rest_of_the_graph_is_shut_down(ros_domain_id, tmp_path):
    bad_policy = NodeSpec(
        "policy_node",
        "multicam_policy",
        "policy_node",
        "multicam_policy.nodes.policy_node",
        {"algorithm": "nope"},
    )
    launcher = Launcher([WAITING_SIM, bad_policy], ros_domain_id, tmp_path)
    with pytest.raises(LaunchError, match="policy_node exited with status 2") as raised, launcher:
        launcher.wait_for_episode(timeout_s=120)
    assert "algorithm" in str(raised.value)
    assert all(code is not None for code in launcher.returncodes().values())


def test_an_episode_that_does_not_finish_in_time_names_who_is_still_running(
    ros_domain_id, tmp_path
):
    launcher = Launcher([WAITING_SIM], ros_domain_id, tmp_path)
    with pytest.raises(LaunchError, match="did not finish.*sim_node"), launcher:
        launcher.wait_for_episode(timeout_s=2)
    assert launcher.returncodes()["sim_node"] is not None


def test_a_node_ignoring_sigint_and_sigterm_is_killed(ros_domain_id, tmp_path, monkeypatch):
    (tmp_path / "stubborn.py").write_text(
        "import signal, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "print('ready', flush=True)\n"
        "time.sleep(600)\n"
    )
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    stubborn = NodeSpec("stubborn", "none", "none", "stubborn")
    launcher = Launcher(
        [stubborn], ros_domain_id, tmp_path / "logs", sigint_timeout_s=0.5, sigterm_timeout_s=0.5
    )
    with launcher:
        wait_until(lambda: "ready" in launcher.log_tail("stubborn"), 30, "the stub to start")
    assert launcher.escalations == {"stubborn": "SIGKILL"}
    assert launcher.returncodes()["stubborn"] == -signal.SIGKILL


def start_run(out: Path, domain_id: int, frames: int = 1000) -> subprocess.Popen:
    """``multicam run`` in its own process, as a user starts it (ROS_DOMAIN_ID exported)."""
    command = [*MULTICAM, *multicam_run_argv(out, frames=frames)]
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    return subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )


def running_graph(launcher: subprocess.Popen, out: Path) -> list[psutil.Process]:
    """Wait until all eight nodes (seven and the lifecycle manager) run and frames reach the bag."""
    parent = psutil.Process(launcher.pid)
    wait_until(lambda: len(parent.children()) == 8, 60, "eight node processes")

    def recording() -> bool:  # a few clouds (460 kB each) are in the bag: frames flow
        return sum(path.stat().st_size for path in (out / "bag").glob("*.mcap")) > 5_000_000

    wait_until(recording, 120, "the recorder to write frames")
    return parent.children()


def test_ctrl_c_shuts_the_whole_graph_down_and_closes_the_bag(tmp_path, ros_domain_id):
    out = tmp_path / "run"
    launcher = start_run(out, ros_domain_id)
    nodes = running_graph(launcher, out)
    launcher.send_signal(signal.SIGINT)
    output, _ = launcher.communicate(timeout=120)
    assert launcher.returncode == 130, output
    assert "interrupted" in output
    assert f"ROS_DOMAIN_ID={ros_domain_id} (from the environment)" in output
    assert alive(nodes) == []
    with BagReader(out / "bag") as bag:  # SIGINT reached the recorder: the bag was closed
        assert bag.complete
        assert bag.topics[topics.TISSUE_POINTS].message_count > 0


def test_a_killed_launcher_takes_its_nodes_with_it(tmp_path, ros_domain_id):
    out = tmp_path / "run"
    launcher = start_run(out, ros_domain_id)
    nodes = running_graph(launcher, out)
    launcher.kill()  # no chance to clean up: the kernel's parent-death signal does it
    launcher.wait()
    gone, still = psutil.wait_procs(nodes, timeout=60)
    assert alive(still) == [], [p.cmdline()[2:3] for p in alive(still)]
    assert os.path.exists(out / "bag")


def test_run_refuses_to_overwrite_a_bag_and_overwrite_removes_only_run_files(tmp_path, capsys):
    from multicam_bringup import cli
    from multicam_bringup.commands.run import RunError, remove_previous_run

    (tmp_path / "bag").mkdir()
    (tmp_path / "logs").mkdir()
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    assert cli.main(["run", "--frames", "10", "--out", str(tmp_path)]) == 2
    assert "never overwritten" in capsys.readouterr().err
    # No run.json lists that bag: it is not a run's, so --overwrite leaves everything.
    with pytest.raises(RunError, match="not written by a multicam run"):
        remove_previous_run(RunOptions(tmp_path))
    (tmp_path / "logs" / "mine.log").write_text("mine")
    (tmp_path / "logs" / "sim_node.log").write_text("the run's")
    (tmp_path / "bag" / "a.mcap").write_text("the run's")
    (tmp_path / "run.json").write_text(
        json.dumps({"files": ["summary.json", "run.json", "logs/sim_node.log", "bag/"]})
    )
    remove_previous_run(RunOptions(tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs", "notes.txt"]
    assert [p.name for p in (tmp_path / "logs").iterdir()] == ["mine.log"]


def test_a_node_that_exits_with_an_error_at_shutdown_is_named_with_its_error_line(
    ros_domain_id, tmp_path, monkeypatch
):
    (tmp_path / "grumpy.py").write_text(
        "import signal, sys, time\n"
        "def leave(signum, frame):\n"
        "    print('error: the stack refused to park', flush=True)\n"
        "    sys.exit(3)\n"
        "signal.signal(signal.SIGINT, leave)\n"
        "print('ready', flush=True)\n"
        "time.sleep(600)\n"
    )
    (tmp_path / "quiet.py").write_text("")  # exits 0 at once
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    nodes = [NodeSpec(name, "none", "none", name) for name in ("grumpy", "quiet")]
    launcher = Launcher(nodes, ros_domain_id, tmp_path / "logs")
    with launcher:
        wait_until(lambda: "ready" in launcher.log_tail("grumpy"), 30, "the stub to start")
        wait_until(lambda: launcher.returncodes()["quiet"] == 0, 30, "the quiet one to exit")
        assert launcher.unclean_exits() == {}  # running or exited 0 is not unclean
    assert launcher.unclean_exits() == {
        "grumpy": "grumpy exited with status 3: the stack refused to park"
    }
