"""Node parameters: declared with descriptors and ranges; bad values rejected with a reason.

Live nodes run as their own processes (real DDS, localhost, a domain of their own); a
real rclpy parameter client sets values the way ``ros2 param set`` does.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future

from multicam_bringup.launcher import Launcher, NodeSpec

from helpers.services import ask_until_answered

SIM = NodeSpec(
    "sim_node",
    "multicam_sim",
    "sim_node",
    "multicam_sim.nodes.sim_node",
    {"start_timeout_s": 3600.0, "frames": 50},
)
POLICY = NodeSpec(
    "policy_node",
    "multicam_policy",
    "policy_node",
    "multicam_policy.nodes.policy_node",
    {"algorithm": "random"},
)
METRICS = NodeSpec(
    "metrics_node",
    "multicam_metrics",
    "metrics_node",
    "multicam_metrics.nodes.metrics_node",
    {"frames": 50},
)
DRIVER = NodeSpec(
    "magnet_driver_1",
    "multicam_sim",
    "magnet_driver_node",
    "multicam_sim.nodes.magnet_driver_node",
    {"camera_id": 1},
)


class ParameterClient:
    """``ros2 param`` in a test: a client node on its own context and domain, one parameter
    client per remote node; every request is idempotent, so one that gets no answer is asked
    again (:func:`helpers.services.ask_until_answered`)."""

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("parameter_test_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.clients: dict[str, AsyncParameterClient] = {}

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def remote(self, node_name: str) -> AsyncParameterClient:
        if node_name not in self.clients:
            client = AsyncParameterClient(self.node, f"/multicam/{node_name}")
            assert client.wait_for_services(timeout_sec=60.0), f"{node_name} never came up"
            self.clients[node_name] = client
        return self.clients[node_name]

    def wait(self, future: Future, timeout_s: float) -> bool:
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        return future.done()

    def set(self, node_name: str, name: str, value: object):
        """The SetParametersResult of setting one parameter at run time."""
        remote = self.remote(node_name)
        request = lambda: remote.set_parameters([Parameter(name, value=value)])
        response = ask_until_answered(request, self.wait, f"set {name}")
        return response.results[0]

    def get(self, node_name: str, name: str):
        remote = self.remote(node_name)
        return ask_until_answered(lambda: remote.get_parameters([name]), self.wait, name).values[0]

    def describe(self, node_name: str, name: str):
        remote = self.remote(node_name)
        request = lambda: remote.describe_parameters([name])
        return ask_until_answered(request, self.wait, f"describe {name}").descriptors[0]


@pytest.fixture(scope="module")
def live(tmp_path_factory) -> Iterator[ParameterClient]:
    """The sim, policy and metrics nodes running (waiting for a graph that never comes)."""
    from multicam_bringup.launcher import lease_domain_id

    with lease_domain_id() as domain_id:
        launcher = Launcher([SIM, POLICY, METRICS], domain_id, tmp_path_factory.mktemp("params"))
        with launcher:
            client = ParameterClient(domain_id)
            try:
                yield client
            finally:
                client.close()
            assert all(code is None for code in launcher.returncodes().values())


def test_out_of_range_value_set_at_run_time_is_rejected_with_the_range(live):
    result = live.set("sim_node", "step_timeout_s", -1.0)
    assert not result.successful
    assert "step_timeout_s" in result.reason and "range" in result.reason.lower()
    assert live.get("sim_node", "step_timeout_s").double_value == 10.0  # unchanged


def test_in_range_value_set_at_run_time_is_accepted(live):
    assert live.set("sim_node", "step_timeout_s", 20.0).successful
    assert live.get("sim_node", "step_timeout_s").double_value == 20.0


def test_structural_parameters_cannot_change_while_running(live):
    for node_name, name, value in [
        ("sim_node", "seed", 5),
        ("sim_node", "mode", "realtime"),
        ("policy_node", "algorithm", "static"),
        ("metrics_node", "frames", 10),
    ]:
        result = live.set(node_name, name, value)
        assert not result.successful, (node_name, name)
        assert "read-only" in result.reason, result.reason


def test_metrics_node_rejects_an_out_of_range_drain_time(live):
    result = live.set("metrics_node", "drain_s", 1000.0)
    assert not result.successful and "drain_s" in result.reason


def test_parameters_are_described_with_their_ranges_and_choices(live):
    frames = live.describe("sim_node", "frames")
    assert frames.type == ParameterType.PARAMETER_INTEGER and frames.read_only
    assert (frames.integer_range[0].from_value, frames.integer_range[0].to_value) == (0, 10_000_000)
    assert frames.description
    algorithm = live.describe("policy_node", "algorithm")
    assert (
        "static" in algorithm.additional_constraints and "jerk" in algorithm.additional_constraints
    )
    timeout = live.describe("sim_node", "step_timeout_s")
    assert timeout.floating_point_range[0].from_value == pytest.approx(0.01)


@contextmanager
def started(spec: NodeSpec, domain_id: int, log_dir: Path) -> Iterator[Launcher]:
    with Launcher([spec], domain_id, log_dir) as launcher:
        yield launcher


@pytest.mark.parametrize(
    ("spec", "parameter", "value", "expected"),
    [
        (SIM, "frames", 0, "frames"),
        (SIM, "mode", "fast", "mode"),
        (SIM, "wait_for_subscribers", ["nowhere=1"], "wait_for_subscribers"),
        (SIM, "frames", -1, "frames"),
        (POLICY, "algorithm", "bogus", "algorithm"),
        (METRICS, "drain_s", -1.0, "drain_s"),
        (DRIVER, "command_source", "policy_node", "command_source='policy_node'"),
    ],
)
def test_bad_start_up_parameter_stops_the_node_with_a_named_error(
    spec, parameter, value, expected, ros_domain_id, tmp_path
):
    bad = NodeSpec(
        spec.name, spec.package, spec.executable, spec.module, {**spec.parameters, parameter: value}
    )
    with started(bad, ros_domain_id, tmp_path) as launcher:
        try:
            status = launcher.processes[bad.name].wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{bad.name} kept running with {parameter}={value!r}")
    assert status == 2
    message = (tmp_path / f"{bad.name}.log").read_text()
    assert "error:" in message and expected in message, message


@pytest.mark.parametrize(
    ("spec", "parameter", "value", "expected"),
    [
        (
            SIM,
            "seed",
            "abc",
            "error: parameter seed='abc' (a string) must be an integer in [0, 2147483647]",
        ),
        (
            DRIVER,
            "camera_id",
            "abc",
            "error: parameter camera_id='abc' (a string) must be an integer in [1, 3]",
        ),
        (
            METRICS,
            "drain_s",
            2,
            "error: parameter drain_s=2 (an integer) must be a number in "
            "[0.0, 60.0] (write it with a decimal point)",
        ),
    ],
)
def test_a_start_up_parameter_of_the_wrong_type_is_one_line_and_exit_2(
    spec, parameter, value, expected, ros_domain_id, tmp_path
):
    bad = NodeSpec(
        spec.name, spec.package, spec.executable, spec.module, {**spec.parameters, parameter: value}
    )
    with started(bad, ros_domain_id, tmp_path) as launcher:
        status = launcher.processes[bad.name].wait(timeout=60)
    assert status == 2
    lines = (tmp_path / f"{bad.name}.log").read_text().strip().splitlines()
    # One line of the node's own (the middleware may add its own warnings before it).
    assert lines[-1] == expected and [line for line in lines if "error:" in line] == [expected]
    assert not any("Traceback" in line for line in lines)


def test_an_unknown_parameter_is_a_warning_naming_it(ros_domain_id, tmp_path):
    spec = NodeSpec(
        DRIVER.name,
        DRIVER.package,
        DRIVER.executable,
        DRIVER.module,
        {"camera_id": 1, "max_step_mm": 50.0, "fps": -1},
    )
    log = tmp_path / f"{spec.name}.log"
    with started(spec, ros_domain_id, tmp_path) as launcher:
        deadline = time.monotonic() + 60
        while "'max_step_mm'" not in (log.read_text() if log.exists() else ""):
            assert time.monotonic() < deadline, log.read_text() if log.exists() else "no log"
            time.sleep(0.2)
        assert launcher.processes[spec.name].poll() is None  # it goes on, without them
    text = log.read_text()
    assert "unknown parameter 'fps' ignored: /multicam/magnet_driver_1 has " in text
    assert "unknown parameter 'max_step_mm' ignored" in text and "Traceback" not in text
