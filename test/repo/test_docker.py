"""docker/: hadolint, the pinned Python set, and compose.yaml's graph (run here, no Docker).

No Docker engine runs on this machine, so the compose file is checked as data and its
services' commands are run as local processes (``ros2 run PKG EXE`` -> ``python -m
PKG.nodes.EXE``, the same entry point) on a domain of the test's own.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from importlib.metadata import entry_points, version
from pathlib import Path

import pytest
import yaml

from multicam_bringup.graph import POLICY_NODE
from multicam_metrics import bags

from helpers.driver_probe import node_env
from helpers.repo import ROOT

DOCKERFILE = ROOT / "docker" / "Dockerfile"
COMPOSE = ROOT / "docker" / "compose.yaml"
NODE_EXECUTABLES = {
    ("multicam_sim", "sim_node"),
    ("multicam_sim", "magnet_driver_node"),
    ("multicam_sim", "lifecycle_manager"),
    ("multicam_policy", "policy_node"),
    ("multicam_metrics", "metrics_node"),
    ("multicam_metrics", "recorder"),
}


def pinned(path: Path) -> dict[str, str]:
    """name -> specifier of every requirement line (comments and -r lines skipped)."""
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line and not line.startswith("-"):
            name, specifier = re.match(r"([A-Za-z0-9_.\-\[\]]+)\s*(.*)", line).groups()
            pins[name.split("[")[0].lower()] = specifier
    return pins


def compose_services() -> dict[str, dict]:
    return yaml.safe_load(COMPOSE.read_text())["services"]


def test_hadolint_passes_on_the_dockerfile() -> None:
    result = subprocess.run(
        [str(Path(sys.executable).parent / "hadolint"), str(DOCKERFILE)],
        check=False,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_image_installs_exactly_the_pinned_set_that_venv_has() -> None:
    text = DOCKERFILE.read_text()
    assert "COPY requirements-core.txt" in text
    commands = text.replace("\\\n", " ")  # continuation lines joined
    installs = re.findall(r"pip install[^\n&]*", commands)
    assert installs, "the Dockerfile installs nothing with pip"
    for command in installs:
        # Either the pinned set itself, or the project's own packages without dependencies.
        assert "-r requirements-core.txt" in command or "--no-deps" in command, command
        assert "==" not in command, f"a version pinned outside requirements-core.txt: {command}"
    assert "requirements-ros.txt" not in text  # ROS comes from apt in the image
    assert "-r requirements-core.txt" in (ROOT / "requirements.txt").read_text()
    pins = pinned(ROOT / "requirements-core.txt")
    exact = {name: spec[2:] for name, spec in pins.items() if spec.startswith("==")}
    assert set(pins) - set(exact) == {"setuptools"}  # the one range: colcon needs < 80
    for name, wanted in exact.items():
        installed = version(name).split("+")[0]  # == ignores a local label such as +cpu
        assert installed == wanted, f"{name}: .venv has {version(name)}, pinned {wanted}"


def test_compose_has_a_service_per_node_on_one_localhost_domain() -> None:
    services = compose_services()
    runs = {}
    for name, service in services.items():
        if name == "net":
            continue
        assert service["network_mode"] == "service:net" and service["ipc"] == "service:net"
        assert service["environment"]["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert (
            service["environment"]["ROS_DOMAIN_ID"]
            == services["net"]["environment"]["ROS_DOMAIN_ID"]
        )
        command = service["command"]
        assert command[:2] == ["ros2", "run"], name
        runs[name] = (command[2], command[3])
        scripts = {
            ep.name
            for ep in entry_points(group="console_scripts")
            if ep.value.startswith(f"{command[2]}.")
        }
        assert command[3] in scripts, f"{name}: no executable {command[3]} in {command[2]}"
    assert set(runs.values()) == NODE_EXECUTABLES
    drivers = [s["command"] for s in services.values() if "magnet_driver_node" in s["command"]]
    assert sorted(c[c.index("-p") + 1] for c in drivers) == [
        "camera_id:=1",
        "camera_id:=2",
        "camera_id:=3",
    ]
    # They obey the graph's policy only, as in every other starter (docs/safety.md), and
    # come up through the lifecycle manager's transitions.
    assert all(f"command_source:={POLICY_NODE}" in c for c in drivers), drivers
    assert all("autostart:=false" in c for c in drivers), drivers
    manager = services["lifecycle_manager"]["command"]
    named = yaml.safe_load(manager[manager.index("-p") + 1].split(":=", 1)[1])
    assert named == [f"/multicam/magnet_driver_{i}" for i in (1, 2, 3)]


def local_command(command: list[str], variables: dict[str, str], runs_dir: Path) -> list[str]:
    """A compose service command as a local process: variables filled, /runs -> runs_dir."""

    def fill(argument: str) -> str:
        argument = re.sub(
            r"\$\{(\w+):-([^}]*)\}", lambda m: variables.get(m.group(1), m.group(2)), argument
        )
        return argument.replace("/runs/", f"{runs_dir}/")

    _, _, package, executable, *rest = [fill(argument) for argument in command]
    return [sys.executable, "-m", f"{package}.nodes.{executable}", *rest]


def test_the_compose_graph_runs_an_episode_and_records_it(ros_domain_id: int, tmp_path) -> None:
    variables = {"MULTICAM_FRAMES": "30", "MULTICAM_ALGORITHM": "random", "MULTICAM_RUN": "c"}
    services = {name: s for name, s in compose_services().items() if name != "net"}
    order = [name for name in services if name != "sim"] + ["sim"]  # as depends_on says
    processes = {}
    logs = tmp_path / "logs"
    logs.mkdir()
    try:
        for name in order:
            command = local_command(services[name]["command"], variables, tmp_path)
            with (logs / f"{name}.log").open("w") as log:
                processes[name] = subprocess.Popen(
                    command,
                    env=node_env(ros_domain_id),
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
        for name in ("sim", "metrics_node", "recorder"):  # each ends by itself
            assert processes[name].wait(timeout=180) == 0, (logs / f"{name}.log").read_text()
    finally:
        for process in processes.values():
            if process.poll() is None:
                os.killpg(process.pid, 2)
                process.wait(timeout=20)
    record = bags.read_run(tmp_path / "c" / "bag")
    assert record.complete and record.frames_present == 30 and record.algorithm == "random"
    assert json.loads((tmp_path / "c" / "sim_stats.json").read_text())["frames"] == 30
    assert (tmp_path / "c" / "metrics.json").exists()


@pytest.mark.parametrize("script", ["entrypoint.sh"])
def test_docker_scripts_are_executable_bash(script: str) -> None:
    path = ROOT / "docker" / script
    assert os.access(path, os.X_OK)
    assert subprocess.run(["bash", "-n", str(path)], check=False).returncode == 0
