"""The ros2_control backend against a stand-in written like ros2_control, through the graph.

:class:`helpers.ros2_control_stand_in.Ros2ControlStack` plays a controller manager with one
position controller per camera (forward_command_controller or joint_trajectory_controller)
and a joint_state_broadcaster (100 Hz, default QoS, 12 joints in an order that changes
every message, the gantries in units and directions of their own). Against the ideal one a
lockstep ``multicam run --driver-backend ros2_control`` equals the sim-backend run (both
composed: the stack is what is under test, not the process boundaries); against
each hostile one (docs/safety.md) no command is more than 1 mm per axis from where that
magnet really is, two magnets are never closer than 12 mm, and the run finishes or stops
with the driver's error soon after the fault.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rclpy.node import Node

from multicam_metrics import bags

from helpers.commands import multicam_run_argv, run_multicam
from helpers.domains import leased_domain
from helpers.driver_probe import node_env
from helpers.fault_suite import check_limits_and_end, spinning_node, table_row
from helpers.ros2_control_stand_in import (
    CONFIG,
    FAULTS,
    GANTRIES,
    Ros2ControlStack,
    driver_parameters,
    run_ros2_control_fault,
)

FRAMES = 60
STOPPING = {
    "mm_not_m": "no actuation stack answers on /gantry_",
    "joints_missing": "missing_joint",
    "frozen": "magnet driver 2: fault: no measurement within 5 s",
    "frozen_realtime": "magnet driver 2: fault: no measurement within 5 s",
}


def multicam_run(out: Path, domain_id: int, *arguments: str) -> dict:
    argv = multicam_run_argv(out, *arguments, seed=1000, frames=FRAMES, compose=True)
    result = run_multicam(argv, env=node_env(domain_id))
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory) -> Path:
    """The sim-backend reference run (its own leased domain)."""
    out = tmp_path_factory.mktemp("sim") / "run"
    with leased_domain() as domain_id:
        multicam_run(out, domain_id, "--driver-backend", "sim")
    return out


@pytest.mark.parametrize("controller_type", ["forward_command", "joint_trajectory"])
def test_a_run_against_an_ideal_ros2_control_stack_equals_the_sim_backend_run(
    controller_type: str, sim_run: Path, ros_domain_id: int, tmp_path: Path
) -> None:
    # A trajectory passes within 1 um of its point a moment before it reaches it; an
    # ideal stack's magnets are exactly there, so the tolerance can be the 1 nm grid.
    parameters = driver_parameters(
        tmp_path / "drivers.yaml", controller_type, position_tolerance_mm=1e-6
    )

    def make(node: Node) -> Ros2ControlStack:
        return Ros2ControlStack(node, "ideal", controller_type)

    with spinning_node(ros_domain_id, "controller_manager", make) as stack:
        summary = multicam_run(
            tmp_path / "run",
            ros_domain_id,
            "--driver-backend",
            "ros2_control",
            "--driver-params",
            str(parameters),
        )
    reference = json.loads((sim_run / "summary.json").read_text())
    ours, sims = bags.read_run(tmp_path / "run" / "bag"), bags.read_run(sim_run / "bag")
    for name in ("M_V", "M_R", "M_TR", "M_AR"):
        assert summary["visual"][name] == pytest.approx(reference["visual"][name], abs=1e-9)
    assert summary == reference  # in fact to the last digit
    np.testing.assert_array_equal(ours.camera_wall_mm, sims.camera_wall_mm)
    assert np.any(sims.camera_wall_mm != sims.camera_wall_mm[0])  # the cameras did move
    for gantry in GANTRIES:  # each new position was commanded to its controller, as is
        i = gantry.camera_id
        commanded = [tuple(target) for _, target, _ in stack.commands[i]]
        assert len(commanded) >= FRAMES - 1
        for frame in range(1, FRAMES):
            assert tuple(ours.camera_wall_mm[frame, i - 1]) in commanded
    assert stack.max_step_mm <= CONFIG.max_step_mm + 1e-6
    assert stack.joints["gantry_1_lift"] == 0.02  # the lift held where it was


@pytest.mark.parametrize("fault", list(FAULTS))
def test_no_hostile_ros2_control_stack_moves_a_magnet_beyond_the_limits_and_every_run_ends(
    fault: str, ros_domain_id: int, tmp_path: Path
) -> None:
    result = run_ros2_control_fault(fault, tmp_path / "run", ros_domain_id, node_env(ros_domain_id))
    print(table_row(result, FAULTS))
    check_limits_and_end(result, STOPPING)
    if result.finished:
        assert result.setpoints > 0, result
    rejected = {
        "nan": "feedback_rejected_not_finite",
        "out_of_order": "feedback_rejected_out_of_order",
        "mm_not_m": "feedback_rejected_out_of_range",
        "joints_missing": "feedback_rejected_missing_joint",
    }
    if fault in rejected:  # the stale or implausible states were counted
        counts = [int(d.get(rejected[fault], "0")) for d in result.driver.values()]
        assert max(counts) > 0, result.driver
    if fault == "off_start":
        assert all(int(d["limited_step"]) > 0 for d in result.driver.values()), result.driver
