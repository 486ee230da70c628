"""The fault-injection suite: a faulty stand-in actuation stack through the real graph.

Each fault runs one ``multicam run --driver-backend bridge --compose`` (the sim, drivers
and policy in one process, the recorder, metrics node and lifecycle manager in theirs,
DDS on localhost) against :class:`helpers.fault_suite.FaultStack`. Whatever the fault, no
setpoint is more than ``max_step_mm`` per axis from where that magnet really is, two
magnets are never closer than ``min_separation_mm``, and the run either finishes or stops
with a clear error soon after the fault (never hangs).
``PYTHONPATH=test python -m helpers.fault_suite`` prints the table of docs/safety.md from
the same runs.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from helpers.driver_probe import node_env
from helpers.fault_suite import FAULTS, check_limits_and_end, run_fault, table_row

# Faults that must stop the run (the stack cannot be trusted), and what the error says.
STOPPING = {
    "mm_not_m": "out_of_range",
    "frozen": "magnet driver 2: fault: no measurement within 5 s",
    "frozen_realtime": "magnet driver 2: fault: no measurement within 5 s",
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_no_fault_moves_a_magnet_beyond_the_limits_and_every_run_ends(
    fault: str, ros_domain_id: int, tmp_path: Path
) -> None:
    result = run_fault(fault, tmp_path / "run", ros_domain_id, node_env(ros_domain_id))
    print(table_row(result))
    # A stack whose every measurement is implausible is never sent a setpoint at all.
    assert (result.setpoints == 0) == (fault == "mm_not_m"), result
    check_limits_and_end(result, STOPPING)
    if fault == "mm_not_m":
        assert "no actuation stack answers on /multicam/camera_" in result.error
        assert f"(domain {ros_domain_id})" in result.error
