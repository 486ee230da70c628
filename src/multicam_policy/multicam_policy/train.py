"""The training loop behind ``multicam train``: A3C + ICM workers, progress, logs, checkpoints.

:func:`train` starts ``workers`` spawned processes (:func:`multicam_policy.a3c.run_worker`)
on one shared agent and shared Adam, then, in this process, gathers their statistics into
a tqdm bar (frames/s, episode reward, r_e, r_i, losses) and a CSV log, writes periodic
checkpoints and, at the end, the final checkpoint and a learning-curve PNG.
Workers train on training seeds only (:func:`multicam_policy.a3c.training_seed`, never the
test sequence 1000). ``resume=True`` continues from ``<out>/<algorithm>.pt`` and its frame
count; ``frames`` is the total to reach. Ctrl-C stops the workers and saves a usable
checkpoint before returning. ``init_from`` starts a new run from another checkpoint's
weights (:func:`multicam_policy.checkpoint.warm_start`: jerk from c3), with a fresh Adam
and a frame count from 0.

Files in ``out_dir``: ``<algorithm>.pt`` (latest checkpoint), ``<algorithm>_log.csv``,
``<algorithm>_curve.png``, and with ``snapshot_every`` > 0 a snapshot every that many
frames, ``<algorithm>_snapshots/<algorithm>_<frames>.pt`` (full checkpoints), from which
``multicam select`` picks one by its reward on sequences outside Table I.

Like CleanRL's single-file loops, the run reads top to bottom: its spec, the worker
start, the supervisor's loop (statistics, log rows, periodic checkpoints, snapshots) and
the orderly stop, over one run's state (:class:`_Run`). The learning-curve plot and the
log reader serve this loop only.
"""

from __future__ import annotations

import csv
import math
import queue
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.multiprocessing as mp
from tqdm import tqdm

from multicam_common.signals import sigterm_as_interrupt
from multicam_policy.a3c import (
    EnvFactory,
    SharedAdam,
    SharedRun,
    UpdateStats,
    WorkerSpec,
    run_worker,
)
from multicam_policy.checkpoint import (
    Checkpoint,
    agent_from_checkpoint,
    file_sha256,
    load_checkpoint,
    require_training_state,
    save_checkpoint,
    warm_start,
)
from multicam_policy.config import TrainingConfig, default_config
from multicam_policy.errors import MulticamPolicyError
from multicam_policy.icm import CuriosityAgent
from multicam_policy.models import observation_layout

LOG_COLUMNS = (
    "frames",
    "elapsed_s",
    "frames_per_s",
    "episodes",
    "episode_mean_r_e",
    "r_e",
    "r_i",
    "policy_loss",
    "value_loss",
    "entropy",
    "inverse_loss",
    "forward_loss",
    "grad_norm",
)
_STAT_COLUMNS = LOG_COLUMNS[5:]  # the per-update statistics, r_e to grad_norm


class TrainingError(MulticamPolicyError, RuntimeError):
    """Training cannot start or a worker failed."""


def make_multicam_env(algorithm: str, seed: int, scene_config: dict | None, frames: int) -> Any:
    """The default env factory: the simulated scene as a Gymnasium env."""
    from multicam_sim.config import SceneConfig
    from multicam_sim.env import MulticamEnv

    config = SceneConfig.from_dict(scene_config) if scene_config else None
    return MulticamEnv(algorithm, seed, config=config, frames=frames)


def default_scene_config() -> dict[str, Any] | None:
    """The default scene config as a dict (None if multicam_sim is not installed)."""
    try:
        from multicam_sim.config import SceneConfig
    except ImportError:
        return None
    return SceneConfig().to_dict()


@dataclass
class TrainResult:
    """What a training run produced."""

    checkpoint: Path
    log: Path
    curve: Path
    frames: int
    interrupted: bool
    rows: list[dict[str, float]] = field(default_factory=list)
    updates_per_worker: list[int] = field(default_factory=list)
    gradient_norm_per_worker: list[float] = field(default_factory=list)


@dataclass
class _Interval:
    """Statistics gathered since the last log row."""

    updates: list[UpdateStats] = field(default_factory=list)
    episode_rewards: list[float] = field(default_factory=list)
    workers: list[int] = field(default_factory=list)

    def row(self, frames: int, elapsed_s: float, frames_per_s: float) -> dict[str, float]:
        def mean(values: list[float]) -> float:
            return sum(values) / len(values) if values else math.nan

        stats = {
            "r_e": [u.extrinsic for u in self.updates],
            "r_i": [u.intrinsic for u in self.updates],
            "policy_loss": [u.policy_loss for u in self.updates],
            "value_loss": [u.value_loss for u in self.updates],
            "entropy": [u.entropy for u in self.updates],
            "inverse_loss": [u.inverse_loss for u in self.updates],
            "forward_loss": [u.forward_loss for u in self.updates],
            "grad_norm": [u.grad_norm for u in self.updates],
        }
        row = {
            "frames": frames,
            "elapsed_s": round(elapsed_s, 2),
            "frames_per_s": round(frames_per_s, 1),
            "episodes": len(self.episode_rewards),
            "episode_mean_r_e": mean(self.episode_rewards),
        }
        row.update({name: mean(values) for name, values in stats.items()})
        return row


def snapshot_path(out_dir: str | Path, algorithm: str, frames: int) -> Path:
    """Where the snapshot of ``algorithm`` at ``frames`` frames goes."""
    return Path(out_dir) / f"{algorithm}_snapshots" / f"{algorithm}_{int(frames):07d}.pt"


def run_checkpoint_path(out_dir: str | Path, algorithm: str) -> Path:
    """``<out_dir>/<algorithm>.pt``: a training run's latest checkpoint."""
    return Path(out_dir) / f"{algorithm}.pt"


def read_log(path: Path) -> list[dict[str, float]]:
    """The rows of a training CSV log as floats."""
    with open(path, newline="") as handle:
        return [
            {
                key: float(value) if value not in ("", "nan") else math.nan
                for key, value in row.items()
            }
            for row in csv.DictReader(handle)
        ]


def plot_learning_curve(log_path: Path, png_path: Path, title: str) -> Path:
    """Plot r_e, r_i and the ICM losses of a CSV log against frames into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_log(log_path)
    frames = [row["frames"] / 1e3 for row in rows]
    figure, axes = plt.subplots(1, 3, figsize=(12, 3.2))
    axes[0].plot(frames, [row["r_e"] for row in rows], label="r_e per frame")
    axes[0].plot(frames, [row["episode_mean_r_e"] for row in rows], ".", label="episode mean r_e")
    axes[0].set_title("extrinsic reward")
    axes[1].plot(frames, [row["r_i"] for row in rows], color="tab:orange")
    axes[1].set_title("intrinsic reward r_i")
    axes[2].plot(frames, [row["inverse_loss"] for row in rows], label="inverse")
    axes[2].plot(frames, [row["forward_loss"] for row in rows], label="forward")
    axes[2].plot(frames, [row["entropy"] for row in rows], label="policy entropy")
    axes[2].set_title("ICM losses, entropy")
    for axis in axes:
        axis.set_xlabel("training frames (thousands)")
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(png_path, dpi=90)
    plt.close(figure)
    return png_path


class _Run:
    """The trainer-process side of one run: shared objects, bookkeeping and files."""

    def __init__(
        self,
        algorithm: str,
        config: TrainingConfig,
        scene_config: dict | None,
        checkpoint: Checkpoint | None,
        run_info: dict[str, Any],
        source: Checkpoint | None = None,
    ) -> None:
        self.algorithm = algorithm
        self.config = config
        self.scene_config = scene_config
        self.run_info = run_info
        self.agent = (
            agent_from_checkpoint(checkpoint)
            if checkpoint
            else CuriosityAgent(observation_layout(algorithm), config)
        )
        self.widened = warm_start(self.agent, source) if source is not None else []
        self.agent.share_memory()
        self.optimizer = SharedAdam(self.agent.parameters(), lr=config.learning_rate)
        if checkpoint is not None:  # a resume: the training-run checkpoint's Adam moments and steps
            self.optimizer.load_shared_state(checkpoint.optimizer_state)
        self.start_frames = checkpoint.frames if checkpoint else 0

    def checkpoint(self, frames: int) -> Checkpoint:
        return Checkpoint(
            algorithm=self.algorithm,
            training_config=self.config,
            scene_config=self.scene_config,
            frames=frames,
            model_state={k: v.clone() for k, v in self.agent.state_dict().items()},
            optimizer_state=self.optimizer.state_dict(),
            run=self.run_info,
        )


@dataclass(frozen=True)
class TrainSpec:
    """One training run as :func:`train` resolved it: what the supervisor runs.

    ``frames`` is the total to reach; ``config`` and ``scene_config`` are the run's (on
    ``resume``, the checkpoint's). A ``command_line`` given to :func:`train` turns this
    into the command that reproduces the run (``multicam train`` passes its own).
    """

    algorithm: str
    workers: int
    frames: int
    seed: int
    out_dir: Path
    resume: bool
    config: TrainingConfig
    scene_config: dict[str, Any] | None
    init_from: Path | None = None
    snapshot_every: int = 0
    env_factory: EnvFactory = make_multicam_env
    progress: bool = True

    @property
    def checkpoint_path(self) -> Path:
        return run_checkpoint_path(self.out_dir, self.algorithm)

    @property
    def log_path(self) -> Path:
        return self.out_dir / f"{self.algorithm}_log.csv"

    @property
    def curve_path(self) -> Path:
        return self.out_dir / f"{self.algorithm}_curve.png"


def train(
    algorithm: str,
    *,
    workers: int = 2,
    frames: int | None = None,
    seed: int = 0,
    out_dir: str | Path = "runs/train",
    resume: bool = False,
    config: TrainingConfig | None = None,
    scene_config: dict[str, Any] | None = None,
    env_factory: EnvFactory = make_multicam_env,
    progress: bool = True,
    init_from: str | Path | None = None,
    snapshot_every: int = 0,
    command_line: Callable[[TrainSpec], str] | None = None,
) -> TrainResult:
    """Train a learned algorithm with A3C + ICM; see the module docstring.

    Args:
        algorithm: one of q3d, c1, c2, c3, jerk.
        workers: worker processes (one core each).
        frames: total training frames to reach (default: the config's ``default_frames``).
        seed: run seed; selects the training sequences and the workers' random streams.
        out_dir: where the checkpoint, CSV log and PNG go.
        resume: continue from ``<out_dir>/<algorithm>.pt`` (its config and frame count).
        config: hyperparameters (default: the algorithm's defaults; on resume, the
            checkpoint's, and a different one given here is an error).
        scene_config: scene parameters as a dict (default: the default ``SceneConfig``).
        env_factory: ``factory(algorithm, seed, scene_config, frames) -> env``.
        progress: show the tqdm bar.
        init_from: a checkpoint (of this or another algorithm) whose weights start a new
            run; its configs are not taken over. Not with ``resume``.
        snapshot_every: keep a snapshot every this many frames (0: none).
        command_line: ``command_line(spec)`` is the command that reproduces the run,
            recorded in its checkpoints as ``run.command`` (``multicam train`` passes
            :func:`multicam_bringup.studies.training.command_line`); without it, none is.

    Raises:
        TrainingError: bad arguments, an existing run without ``resume``, a failed worker.
        CheckpointError: ``resume`` with a missing or mismatching checkpoint, or an
            inference one (:class:`~multicam_policy.checkpoint.InferenceCheckpointError`:
            no Adam moments to continue with); an ``init_from`` checkpoint that is
            unreadable or whose weights do not fit.
    """
    if workers < 1:
        raise TrainingError(f"workers must be >= 1, got {workers}")
    if seed < 0:
        raise TrainingError(f"seed must be >= 0, got {seed}")
    if snapshot_every < 0:
        raise TrainingError(f"snapshot_every must be >= 0 (0: no snapshots), got {snapshot_every}")
    if resume and init_from is not None:
        raise TrainingError("--init-from starts a new run; it cannot be combined with --resume")
    out_dir = Path(out_dir)
    init_from = Path(init_from) if init_from is not None else None
    checkpoint_path = run_checkpoint_path(out_dir, algorithm)
    config = config or (None if resume else default_config(algorithm))
    loaded = None
    if resume:
        loaded = load_checkpoint(checkpoint_path, algorithm=algorithm, training_config=config)
        require_training_state(loaded, checkpoint_path)
        config = loaded.training_config
        scene_config = loaded.scene_config
    elif checkpoint_path.exists():
        raise TrainingError(
            f"{checkpoint_path} exists: pass --resume to continue it or choose another --out"
        )
    elif scene_config is None and env_factory is make_multicam_env:
        scene_config = default_scene_config()
    target = int(frames if frames is not None else config.default_frames)
    if target < 1:
        raise TrainingError(f"frames must be >= 1, got {target}")
    out_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    source = load_checkpoint(init_from) if init_from is not None else None
    spec = TrainSpec(
        algorithm=algorithm,
        workers=workers,
        frames=target,
        seed=seed,
        out_dir=out_dir,
        resume=resume,
        config=config,
        scene_config=scene_config,
        init_from=init_from,
        snapshot_every=snapshot_every,
        env_factory=env_factory,
        progress=progress,
    )
    run_info: dict[str, Any] = {"workers": workers, "seed": seed, "frames": target}
    if command_line is not None:
        run_info["command"] = command_line(spec)
    if loaded is not None and loaded.run.get("command"):
        run_info["previous_commands"] = [
            *loaded.run.get("previous_commands", []),
            loaded.run["command"],
        ]
    if source is not None:
        run_info["init_from"] = _source_info(init_from, source)
    elif loaded is not None and "init_from" in loaded.run:
        run_info["init_from"] = loaded.run["init_from"]
    with torch.random.fork_rng(devices=[]):  # the run seed fixes the initial weights too
        torch.manual_seed(seed)
        run = _Run(algorithm, config, scene_config, loaded, run_info, source)
    if source is not None:
        widened = ", ".join(run.widened) or "none"
        print(
            f"warm start from {init_from} ({source.algorithm}, {source.frames} frames); "
            f"widened with zero weights: {widened}",
            file=sys.stderr,
        )
    return _supervise(run, spec)


def _source_info(path: Path, source: Checkpoint) -> dict[str, Any]:
    """What a warm start came from: enough to trace the weights and their training time."""
    info = {
        "path": str(path),
        "sha256": file_sha256(path),
        "algorithm": source.algorithm,
        "frames": source.frames,
        "commands": [*source.run.get("previous_commands", []), source.run.get("command", "")],
    }
    if "exported_from" in source.run:  # an inference checkpoint: its training-run file
        info["exported_from"] = source.run["exported_from"]
    return info


def _supervise(run: _Run, spec: TrainSpec) -> TrainResult:
    """Run ``spec.workers`` workers on ``run``'s shared agent to ``spec.frames``: progress,
    CSV log, periodic checkpoints and snapshots, Ctrl-C, the final checkpoint and curve."""
    workers, target, snapshot_every = spec.workers, spec.frames, spec.snapshot_every
    checkpoint_path, log_path = spec.checkpoint_path, spec.log_path
    context = mp.get_context("spawn")
    frames = context.Value("q", run.start_frames)
    shared = SharedRun(
        run.agent,
        run.optimizer,
        frames,
        context.Event(),
        context.Queue(),
        context.Array("d", workers),
        context.Lock(),
    )
    previous_rows = read_log(log_path) if spec.resume and log_path.exists() else []
    elapsed_before = previous_rows[-1]["elapsed_s"] if previous_rows else 0.0
    mode = "a" if previous_rows else "w"
    processes = [
        context.Process(
            target=run_worker,
            daemon=True,
            name=f"a3c-worker-{index}",
            args=(
                WorkerSpec(
                    run.algorithm,
                    run.config,
                    run.scene_config,
                    spec.env_factory,
                    spec.seed,
                    index,
                    target,
                ),
                shared,
            ),
        )
        for index in range(workers)
    ]
    interval, rows, errors = _Interval(), [], []
    updates_per_worker = [0] * workers
    started = time.monotonic()
    next_log = run.start_frames + run.config.log_every_frames
    next_checkpoint = run.start_frames + run.config.checkpoint_every_frames
    next_snapshot = _next_multiple(run.start_frames, snapshot_every)
    interrupted = False
    bar = tqdm(
        total=target,
        initial=run.start_frames,
        unit="frame",
        disable=not spec.progress,
        desc=f"train {run.algorithm}",
        dynamic_ncols=True,
        mininterval=1.0,
    )
    with open(log_path, mode, newline="") as handle, bar, sigterm_as_interrupt():
        writer = csv.DictWriter(handle, LOG_COLUMNS)
        if mode == "w":
            writer.writeheader()
        for process in processes:
            process.start()
        try:
            while any(p.is_alive() for p in processes) or not shared.messages.empty():
                _drain(shared.messages, interval, errors, timeout=0.2)
                if errors:
                    break
                done = frames.value
                bar.update(min(done, target) - bar.n)
                if done >= next_log or (done >= target and interval.updates):
                    wall = time.monotonic() - started
                    speed = (done - run.start_frames) / max(wall, 1e-9)
                    row = interval.row(done, elapsed_before + wall, speed)
                    for worker in interval.workers:
                        updates_per_worker[worker] += 1
                    writer.writerow(row)
                    handle.flush()
                    rows.append(row)
                    bar.set_postfix(
                        fps=f"{speed:.0f}",
                        ep_r_e=f"{row['episode_mean_r_e']:.3f}",
                        r_e=f"{row['r_e']:.3f}",
                        r_i=f"{row['r_i']:.4f}",
                        inv=f"{row['inverse_loss']:.2f}",
                        fwd=f"{row['forward_loss']:.3f}",
                    )
                    interval = _Interval()
                    next_log = done + run.config.log_every_frames
                if done >= next_checkpoint:
                    save_checkpoint(checkpoint_path, run.checkpoint(done))
                    next_checkpoint = done + run.config.checkpoint_every_frames
                if snapshot_every and done >= next_snapshot:
                    save_checkpoint(
                        snapshot_path(checkpoint_path.parent, run.algorithm, done),
                        run.checkpoint(done),
                    )
                    next_snapshot = _next_multiple(done, snapshot_every)
        except KeyboardInterrupt:
            interrupted = True
            tqdm.write("interrupted: stopping the workers and saving a checkpoint", file=sys.stderr)
        finally:
            shared.stop.set()
            _stop(processes, shared.messages, interval, errors)
    if errors:
        raise TrainingError(f"worker failed: {errors[0]}")
    final_frames = frames.value
    final = run.checkpoint(final_frames)
    save_checkpoint(checkpoint_path, final)
    if snapshot_every:
        save_checkpoint(snapshot_path(checkpoint_path.parent, run.algorithm, final_frames), final)
    plot_learning_curve(log_path, spec.curve_path, f"{run.algorithm}: {final_frames} frames")
    for worker in interval.workers:  # updates after the last log row
        updates_per_worker[worker] += 1
    return TrainResult(
        checkpoint_path,
        log_path,
        spec.curve_path,
        final_frames,
        interrupted,
        previous_rows + rows,
        updates_per_worker,
        list(shared.contributions),
    )


def _next_multiple(frames: int, every: int) -> int:
    """The first multiple of ``every`` above ``frames`` (0 when ``every`` is 0: off)."""
    return (frames // every + 1) * every if every else 0


def _drain(messages: Any, interval: _Interval, errors: list[str], timeout: float) -> None:
    try:
        kind, worker, payload = messages.get(timeout=timeout)
    except queue.Empty:
        return
    while True:
        if kind == "update":
            interval.updates.append(payload)
            interval.workers.append(worker)
        elif kind == "episode":
            interval.episode_rewards.append(payload.extrinsic / max(payload.frames, 1))
        elif kind == "error":
            errors.append(f"worker {worker}: {payload}")
        try:
            kind, worker, payload = messages.get_nowait()
        except queue.Empty:
            return


def _stop(processes: list[Any], messages: Any, interval: _Interval, errors: list[str]) -> None:
    """Join the workers, draining their queue so none blocks on a full pipe."""
    deadline = time.monotonic() + 30.0
    while any(p.is_alive() for p in processes) and time.monotonic() < deadline:
        _drain(messages, interval, errors, timeout=0.1)
    for process in processes:
        if process.is_alive():
            process.terminate()
        process.join(timeout=5.0)
