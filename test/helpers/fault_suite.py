"""A fault-injection stand-in actuation stack, run through the real graph (docs/safety.md).

:class:`FaultStack` plays the actuation stack behind the bridge backend for all three
cameras: it moves its (simulated, "real") magnets on each setpoint, answers with the
measured position and publishes it every 0.1 s, and injects one fault. It records, for
every setpoint it receives, how far the setpoint is from where that magnet really is, and
the smallest distance between two real magnets. :func:`run_fault` runs one
``multicam run --driver-backend bridge --compose`` against it (the sim, the drivers and
the policy in one process: the stack is what is under test, and the composed graph's
start-up costs a fault run about a quarter less CPU, 8.4 s against 11.5 s);
``PYTHONPATH=test python -m helpers.fault_suite`` prints the table of docs/safety.md (one
row per fault, as measured).
"""

from __future__ import annotations

import json
import re
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.qos import topic_qos
from multicam_common.units import quantise_mm
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig

from helpers.commands import multicam_run_argv, run_multicam
from helpers.domains import leased_domain

CONFIG = SceneConfig()
FPS = CONFIG.fps
START_MM = start_positions(CONFIG)
FEEDBACK_TIMEOUT_S = 5.0  # the driver's default
FRAMES = 45
FRAMES_REALTIME = 300  # 10 s at 30 Hz: longer than the feedback timeout
PERIOD_S = 0.1  # the stack's periodic feedback
OFF_TRIANGLE_MM = np.array([[7.0, -8.0], [-6.0, 7.0], [8.0, 6.0]])

FAULTS: dict[str, str] = {
    "ideal": "echoes every setpoint (the reference)",
    "off_triangle": "magnets start 7-11 mm off the start triangle",
    "rate_limit": "moves at most 0.4 mm per axis per setpoint",
    "delay": "answers every setpoint 0.3 s late",
    "drop": "drops every third answer (the periodic feedback still comes)",
    "duplicate": "sends every answer twice",
    "reorder": "re-sends the previous answer after each new one (out of order)",
    "mm_not_m": "reports positions in mm where metres are due (x1000)",
    "nan": "every fourth answer is NaN (the right one follows)",
    "frozen": "camera 2's actuator goes silent after 20 setpoints",
    "frozen_realtime": "as frozen, in a realtime run",
    "die_and_return": "the whole stack dies after 20 setpoints and is back 2 s later",
}


@dataclass
class FaultResult:
    """What one run against the faulty stack measured."""

    fault: str
    returncode: int
    error: str
    seconds_after_fault: float | None  # run end - fault onset (faults that stop a run)
    error_after_fault: float | None  # the logged error's time - fault onset
    max_step_mm: float  # largest |setpoint - real position| on an axis
    min_separation_mm: float  # smallest distance between two real magnets
    setpoints: int
    driver: dict[str, dict[str, str]] = field(default_factory=dict)  # last diagnostics

    @property
    def finished(self) -> bool:
        return self.returncode == 0


class FaultStack:
    """Three simulated actuators behind the bridge topics, with one fault injected."""

    def __init__(self, node: Node, fault: str, mode: str) -> None:
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; one of {', '.join(FAULTS)}")
        self.node, self.fault, self.mode = node, fault, mode
        offset = OFF_TRIANGLE_MM if fault == "off_triangle" else np.zeros((3, 2))
        self.real = quantise_mm(START_MM + offset)  # where each magnet really is (mm)
        self.stamps = {i: convert.stamp_from_frame(0, FPS) for i in topics.CAMERA_IDS}
        self.answers: dict[int, list[PointStamped]] = {i: [] for i in topics.CAMERA_IDS}
        self.received = dict.fromkeys(topics.CAMERA_IDS, 0)
        self.max_step_mm = 0.0
        self.min_separation_mm = self.separation()
        self.fault_at: float | None = None
        self.fault_wall: float | None = None
        self.lock = threading.Lock()
        self.delayed: deque[tuple[float, int, PointStamped]] = deque()
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.publishers: dict[int, object] = {}
        self.subscriptions: list = []
        self.connect()
        node.create_timer(PERIOD_S, self.periodic)
        node.create_timer(0.02, self.send_delayed)
        node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, self.on_diagnostics, topic_qos(topics.DIAGNOSTICS)
        )

    # --- the ROS side ---------------------------------------------------------------------
    def connect(self) -> None:
        for i in topics.CAMERA_IDS:
            feedback = topics.magnet_feedback(i)
            self.publishers[i] = self.node.create_publisher(
                PointStamped, feedback, topic_qos(feedback, self.mode)
            )
            setpoint = topics.magnet_setpoint(i)
            self.subscriptions.append(
                self.node.create_subscription(
                    PointStamped,
                    setpoint,
                    lambda m, i=i: self.on_setpoint(i, m),
                    topic_qos(setpoint, self.mode),
                )
            )

    def disconnect(self) -> None:
        for publisher in self.publishers.values():
            self.node.destroy_publisher(publisher)
        for subscription in self.subscriptions:
            self.node.destroy_subscription(subscription)
        self.publishers, self.subscriptions = {}, []

    def on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.name.startswith("multicam/magnet_driver_"):
                values = {kv.key: kv.value for kv in status.values}
                self.diagnostics[status.name] = {"message": status.message, **values}

    # --- the actuators --------------------------------------------------------------------
    def separation(self) -> float:
        real = self.real
        return float(
            min(np.linalg.norm(real[a] - real[b]) for a in range(3) for b in range(a + 1, 3))
        )

    def silent(self, camera_id: int) -> bool:
        if self.fault in ("frozen", "frozen_realtime"):
            return camera_id == 2 and self.received[2] > 20
        return not self.publishers

    def on_setpoint(self, camera_id: int, message: PointStamped) -> None:
        with self.lock:
            self.received[camera_id] += 1
            index = camera_id - 1
            target = convert.point_from_message(message)[:2] * 1000.0
            move = target - self.real[index]
            self.max_step_mm = max(self.max_step_mm, float(np.max(np.abs(move))))
            if self.silent(camera_id):  # a frozen actuator: it neither moves nor answers
                if self.fault_at is None:
                    self.fault_at, self.fault_wall = time.monotonic(), time.time()
                return
            if self.fault == "rate_limit":
                move = np.clip(move, -0.4, 0.4)
            self.real[index] = quantise_mm(self.real[index] + move)
            self.min_separation_mm = min(self.min_separation_mm, self.separation())
            self.stamps[camera_id] = message.header.stamp
            self.answer(camera_id)
            if self.fault == "die_and_return" and sum(self.received.values()) == 60:
                self.fault_at, self.fault_wall = time.monotonic(), time.time()
                self.timers = [self.node.create_timer(0.01, self.die)]

    def die(self) -> None:
        self.node.destroy_timer(self.timers.pop())
        with self.lock:
            self.disconnect()
        self.timers.append(self.node.create_timer(2.0, self.come_back))

    def come_back(self) -> None:
        self.node.destroy_timer(self.timers.pop())
        with self.lock:
            self.connect()

    def measurement(self, camera_id: int) -> PointStamped:
        header = Header(stamp=self.stamps[camera_id], frame_id=topics.WALL_FRAME)
        scale = 1.0 if self.fault == "mm_not_m" else 1.0 / 1000.0
        return convert.point_to_message(self.real[camera_id - 1] * scale, header)

    def answer(self, camera_id: int) -> None:
        message = self.measurement(camera_id)
        count = self.received[camera_id]
        previous = self.answers[camera_id][-1] if self.answers[camera_id] else None
        self.answers[camera_id].append(message)
        publisher = self.publishers[camera_id]
        if self.fault == "delay":
            self.delayed.append((time.monotonic() + 0.3, camera_id, message))
        elif self.fault == "drop" and count % 3 == 0:
            pass
        elif self.fault == "nan" and count % 4 == 0:
            nan = convert.point_to_message([float("nan")] * 3, message.header)
            publisher.publish(nan)
            publisher.publish(message)
        else:
            publisher.publish(message)
            if self.fault == "duplicate":
                publisher.publish(message)
            if self.fault == "reorder" and previous is not None:
                publisher.publish(previous)

    def periodic(self) -> None:
        with self.lock:
            if (
                self.fault == "mm_not_m"
                and self.fault_at is None
                and all(p.get_subscription_count() > 0 for p in self.publishers.values())
            ):  # the drivers are up and hear only implausible measurements from now on
                self.fault_at, self.fault_wall = time.monotonic(), time.time()
            for camera_id in list(self.publishers):
                if not self.silent(camera_id):
                    self.publishers[camera_id].publish(self.measurement(camera_id))

    def send_delayed(self) -> None:
        with self.lock:
            while self.delayed and self.delayed[0][0] <= time.monotonic():
                _, camera_id, message = self.delayed.popleft()
                if camera_id in self.publishers:
                    self.publishers[camera_id].publish(message)


def logged_error(log_dir: Path, error: str) -> re.Match | None:
    """The node log line (``[ERROR] [time] [node]: ...``) of the error the run reported."""
    for log in sorted(log_dir.glob("*.log")):
        text = log.read_text(errors="replace")
        for line in re.finditer(r"\[ERROR\] \[(\d+\.\d+)\] \[[^\]]*\]: (.+)", text):
            if error and line.group(2) in error:
                return line
    return None


def run_fault(
    fault: str,
    out: Path,
    domain_id: int,
    env: dict[str, str],
    make_stack=FaultStack,
    backend: str = "bridge",
    extra_arguments: tuple[str, ...] = (),
) -> FaultResult:
    """One ``multicam run --driver-backend BACKEND --compose`` against
    ``make_stack(node, fault, mode)`` (by default the bridge's :class:`FaultStack`)."""
    mode = "realtime" if fault.endswith("_realtime") else "lockstep"
    with spinning_node(domain_id, "fault_stack", lambda n: make_stack(n, fault, mode)) as stack:
        frames = FRAMES_REALTIME if mode == "realtime" else FRAMES
        argv = multicam_run_argv(
            out,
            *extra_arguments,
            seed=1000,
            mode=mode,
            frames=frames,
            driver_backend=backend,
            domain_id=domain_id,
            compose=True,
        )
        result = run_multicam(argv, env=env, timeout_s=600)
        ended = time.monotonic()
        time.sleep(0.5)  # the drivers' last diagnostics
    error = "" if result.returncode == 0 else result.stderr.strip().splitlines()[-1]
    logged = logged_error(out / "logs", error)
    return FaultResult(
        fault=fault,
        returncode=result.returncode,
        error=error,
        seconds_after_fault=None if stack.fault_at is None else ended - stack.fault_at,
        error_after_fault=(
            float(logged.group(1)) - stack.fault_wall
            if logged and stack.fault_wall is not None
            else None
        ),
        max_step_mm=stack.max_step_mm,
        min_separation_mm=stack.min_separation_mm,
        setpoints=sum(stack.received.values()),
        driver=dict(stack.diagnostics),
    )


@contextmanager
def spinning_node(domain_id: int, name: str, make: Callable[[Node], object]) -> Iterator[object]:
    """A node of its own context on ``domain_id``, spun in a thread; yields ``make(node)``."""
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node(name, namespace=topics.NAMESPACE, context=context)
    made = make(node)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.02)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        yield made
    finally:
        stop.set()
        spinner.join()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


STOP_S = 5.0  # the fault's detection -> the sim's error (generous: a loaded 2-core machine)
SHUTDOWN_S = 20.0  # ... -> every node gone, the bag closed (the ordered shutdown)


def check_limits_and_end(result: FaultResult, stopping: dict[str, str]) -> None:
    """What every fault run must show: no setpoint beyond ``max_step_mm`` of the real
    magnet, no two magnets closer than ``min_separation_mm``, and a run that finishes, or
    (a fault in ``stopping``) stops with the expected error soon after the fault."""
    assert result.max_step_mm <= CONFIG.max_step_mm + 1e-6, result
    assert result.min_separation_mm >= CONFIG.min_separation_mm - 1e-6, result
    if result.fault in stopping:
        assert not result.finished, result
        assert stopping[result.fault] in result.error, result.error
        assert result.error_after_fault is not None, result.error
        assert result.error_after_fault <= FEEDBACK_TIMEOUT_S + STOP_S, result
        assert result.seconds_after_fault <= FEEDBACK_TIMEOUT_S + SHUTDOWN_S, result
    else:
        assert result.finished, result.error


def driver_summary(result: FaultResult) -> str:
    """What the drivers did, from their last diagnostics (counters that are not zero)."""
    parts = []
    for name, values in sorted(result.driver.items()):
        camera = name.rsplit("_", 1)[-1]
        counts = {
            key.removeprefix("feedback_rejected_").removeprefix("limited_"): value
            for key, value in values.items()
            if (
                key.startswith("feedback_rejected_")
                or key.startswith("limited_")
                or key in ("faults", "feedback_timeouts")
            )
            and value not in ("0", "")
        }
        state = values.get("state", "?")
        text = ", ".join(f"{k} {v}" for k, v in counts.items())
        parts.append(f"c{camera} {state}" + (f" ({text})" if text else ""))
    return "; ".join(parts)


def short_error(error: str) -> str:
    """The sim's message out of ``multicam run``'s last line (without the log prefix)."""
    messages = re.findall(r"\[multicam\.sim_node\]: (.*?)(?: \| |$)", error)
    return messages[-1] if messages else error  # the newest: the sim's last word


def table_row(result: FaultResult, descriptions: dict[str, str] = FAULTS) -> str:
    outcome = "finished" if result.finished else f"stopped: {short_error(result.error)}"
    if result.error_after_fault is not None and not result.finished:
        outcome += f" (the sim stopped {result.error_after_fault:.1f} s after the fault"
        if result.seconds_after_fault is not None:
            outcome += f", the graph was down {result.seconds_after_fault:.1f} s after"
        outcome += ")"
    return (
        f"| {result.fault} | {descriptions[result.fault]} | {driver_summary(result)} | "
        f"{result.max_step_mm:.6f} / {CONFIG.max_step_mm:g} | "
        f"{result.min_separation_mm:.2f} / {CONFIG.min_separation_mm:g} | {outcome} |"
    )


TABLE_HEAD = (
    "| fault | the stand-in stack | what the drivers did (last diagnostics) | largest setpoint "
    "step from the real magnet, mm / limit | min separation, mm / limit | run |\n"
    "|---|---|---|---|---|---|"
)


def print_table(faults: list[str], run=run_fault, descriptions: dict[str, str] = FAULTS) -> int:
    """Run ``faults`` one by one with ``run`` and print the table of docs/safety.md."""
    import os
    import tempfile

    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for fault in faults:
            with leased_domain() as domain_id:
                env = {
                    **os.environ,
                    "ROS_DOMAIN_ID": str(domain_id),
                    "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                }
                result = run(fault, Path(folder) / fault, domain_id, env)
            rows.append(table_row(result, descriptions))
            print(rows[-1], file=sys.stderr, flush=True)
            print(json.dumps({"fault": fault, "driver": result.driver}), file=sys.stderr)
    print(TABLE_HEAD)
    print("\n".join(rows))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``PYTHONPATH=test python -m helpers.fault_suite [FAULT ...]``: run the faults, print
    the table."""
    return print_table((argv if argv is not None else sys.argv[1:]) or list(FAULTS))


if __name__ == "__main__":
    raise SystemExit(main())
