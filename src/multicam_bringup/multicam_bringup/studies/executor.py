"""Tasks, their outcomes, the executor of this process and the one failure policy.

An :class:`Executor` runs a study's :class:`Task` s: ``map(tasks, desc)`` yields one
:class:`Outcome` per task as it ends, under one tqdm bar that counts the study (the tasks
done before, then each one ending) and shows what is running and how many failed.
:class:`LocalExecutor` runs them one after another in this process;
:class:`~multicam_bringup.studies.ray_executor.RayExecutor` hands them to Ray
(``--ray ADDRESS``); :class:`~multicam_bringup.studies.graph_runs.WarmGraphExecutor` runs
graph runs through one started graph. An executor is a context manager: what it holds
(a Ray session) ends with the block.

The failure policy, the same for every command and executor: a task that raises is a
failed :class:`Outcome` (its reason in one line, printed as ``<desc>: FAILED <task>:
<why>`` when it ends); the other tasks go on; the command keeps what finished (each
command's resume) and then ends with :class:`StudyFailedError` naming every failed task
(exit 2), and the same command runs them again. Ctrl-C / SIGTERM is no failure: the
KeyboardInterrupt ends ``map`` (the running tasks stopped first) and the command exits
130.
"""

from __future__ import annotations

import socket
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from multicam_bringup.errors import MulticamBringupError
from multicam_common.errors import MulticamError

CPUS_PER_EPISODE = 1  # an in-process episode
TASK_LOGS = "ray_logs"  # under a study's folder: each task's output on its worker


class StudyFailedError(MulticamBringupError, RuntimeError):
    """Tasks of a study failed while the others ran (the message names every failed one)."""

    def __init__(self, failed: Iterable[str], total: int, noun: str, resumes: bool = True):
        names = list(failed)
        again = "; the same command runs them again"
        super().__init__(
            f"{len(names)} of {total} {noun} failed ({', '.join(names)}){again}"
            + (" and keeps the finished ones" if resumes else "")
        )


@dataclass(frozen=True)
class Task:
    """One unit of a study.

    Attributes:
        name: what the progress bar and the messages call it (e.g. ``static-seed1000``).
        function: a module-level function (Ray pickles it by reference).
        args: its positional arguments (picklable).
        cpus: the CPUs it occupies while it runs (Ray's ``num_cpus``).
        log: the file its stdout / stderr go to on a Ray worker (its parent is created);
            a failure on Ray names it.
    """

    name: str
    function: Callable[..., Any]
    args: tuple
    cpus: float
    log: Path


@dataclass(frozen=True)
class Outcome:
    """What came back of one task: its value, or the reason it failed.

    Attributes:
        task: the task.
        value: what its function returned (None when it failed).
        error: one line on why it failed ("" when it did not).
        host: the machine it ran on.
        seconds: its wall time there.
    """

    task: Task
    value: Any = None
    error: str = ""
    host: str = ""
    seconds: float = 0.0

    @property
    def failed(self) -> bool:
        return bool(self.error)


def finished(outcomes: Iterable[Outcome], failed: dict[str, str]) -> Iterator[Outcome]:
    """The outcomes that have a value, in the order they came; each failed one (printed
    when it ended) goes into ``failed`` as task name -> reason, and the rest go on."""
    for outcome in outcomes:
        if outcome.failed:
            failed[outcome.task.name] = outcome.error
        else:
            yield outcome


def failure_reason(error: BaseException) -> str:
    """One line on why a task failed: a project error's own message, else the type and
    message of the exception (at most 400 characters)."""
    text = " ".join(str(error).split())
    if isinstance(error, MulticamError):
        return text
    return f"{type(error).__name__}: {text[:400]}"


def failed_here(task: Task, error: Exception, seconds: float = 0.0) -> Outcome:
    """The outcome of ``task`` that raised ``error`` in this process; the traceback is
    printed when it is not a project error (a bug rather than a run that failed)."""
    if not isinstance(error, MulticamError):
        from tqdm import tqdm

        tqdm.write(traceback.format_exc().rstrip(), file=sys.stderr)
    return Outcome(task, error=failure_reason(error), host=socket.gethostname(), seconds=seconds)


def run_here(task: Task) -> Outcome:
    """``task`` run in this process (its output where this process's goes)."""
    started = time.monotonic()
    try:
        value = task.function(*task.args)
    except Exception as error:  # noqa: BLE001 - the failure policy: any error fails the task
        return failed_here(task, error, time.monotonic() - started)
    return Outcome(task, value, host=socket.gethostname(), seconds=time.monotonic() - started)


class StudyBar:
    """The one tqdm bar of a study (on stderr): done of total, what is running, failed."""

    def __init__(self, desc: str, done: int, total: int, quiet: bool = False):
        from tqdm import tqdm

        self.desc, self.failed, self.shown = desc, 0, ""
        self.bar = tqdm(
            total=total, initial=done, desc=desc, unit="task", file=sys.stderr, disable=quiet
        )

    def running(self, what: str) -> None:
        """Show ``what`` runs (a task's name, or how many run)."""
        state = f"running {what}, failed {self.failed}"
        if state != self.shown:
            self.bar.set_postfix_str(state)
            self.shown = state

    def ended(self, outcome: Outcome) -> None:
        """Count ``outcome``; a failure is printed with its reason."""
        if outcome.failed:
            self.failed += 1
            self.bar.write(
                f"{self.desc}: FAILED {outcome.task.name}: {outcome.error}", file=sys.stderr
            )
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


class Executor:
    """Runs a study's tasks; every implementation yields the same :class:`Outcome` s and
    follows the module's failure policy.

    Args:
        quiet: no progress bar (failures are still printed).
    """

    def __init__(self, quiet: bool = False):
        self.quiet = quiet

    def __enter__(self) -> Executor:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Let go of what the executor holds (nothing here)."""

    def map(self, tasks: Sequence[Task], desc: str, done: int = 0) -> Iterator[Outcome]:
        """Run ``tasks``; yield each one's :class:`Outcome` as it ends.

        Args:
            tasks: the study's tasks still to run (none: nothing is started).
            desc: the bar's and the failure messages' name of the study.
            done: how many of the study's tasks were done before (the bar starts there).

        Raises:
            KeyboardInterrupt: Ctrl-C / SIGTERM, once the running tasks were stopped.
        """
        tasks = list(tasks)
        if not tasks:
            return
        bar = StudyBar(desc, done, done + len(tasks), self.quiet)
        try:
            for outcome in self._outcomes(tasks, bar):
                bar.ended(outcome)
                yield outcome
        finally:
            bar.close()

    def _outcomes(self, tasks: list[Task], bar: StudyBar) -> Iterator[Outcome]:
        raise NotImplementedError


class LocalExecutor(Executor):
    """The tasks one after another in this process, in their order."""

    def _outcomes(self, tasks: list[Task], bar: StudyBar) -> Iterator[Outcome]:
        for task in tasks:
            bar.running(task.name)
            yield run_here(task)
