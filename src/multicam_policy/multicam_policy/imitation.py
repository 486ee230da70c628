"""Behaviour cloning: a learned algorithm's network imitates a teacher (the planner).

``multicam train ALGO --imitate planner`` runs :func:`imitate`:

1. **Demonstrations.** The teacher (:class:`multicam_policy.planner.ScenePlanner`) drives
   episodes on training sequences (:func:`multicam_policy.a3c.training_seed` of the run
   seed, never the test sequence 1000). On every decision frame (each ``action_repeat``-th
   frame, the learner's own frame skip) the learner's observation and the teacher's move
   are kept. With probability ``noise`` a decision executes a uniformly random move
   instead (held for the interval, as the learner holds its moves), while the label stays
   the teacher's: the data then also shows how the teacher recovers from a step off its
   path (DART, Laskey et al. 2017), which a learner that errs needs. Started from a
   student (``--init-from``, an earlier clone), a decision executes the student's own
   sampled move with probability ``student_share``, the teacher still labelling every
   decision: the states the student itself reaches are in the data (DAgger, Ross et al.
   2011). The planner's plan is a function of the present state, so it can label any
   state the student leads it to.
2. **Cloning.** The actor-critic is fitted to the data: the cross-entropy of the teacher's
   move on each of the 6 factorised axes, plus ``value_weight`` x the squared error of the
   value against the discounted return of r_e (with the motion penalty for jerk) that the
   demonstration earned, so that an A3C run started from it (``--init-from``) starts with
   a critic that knows the task. The ICM keeps its initial weights.

The result is an inference-kind checkpoint (no A3C optimizer state: an A3C run continues
from it with ``--init-from``, not ``--resume``) whose ``run.imitation`` records the
teacher, its settings, the demonstrations and the fit.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from multicam_policy.a3c import training_seed
from multicam_policy.checkpoint import Checkpoint, save_checkpoint
from multicam_policy.config import TrainingConfig, TrainingConfigError, default_config
from multicam_policy.errors import MulticamPolicyError
from multicam_policy.icm import CuriosityAgent
from multicam_policy.models import CHOICES, observation_layout, observation_to_tensors

TEACHERS = ("planner",)


class ImitationError(MulticamPolicyError, ValueError):
    """Behaviour cloning cannot start: a bad setting, teacher or output folder."""


def _help(text: str, default: Any) -> Any:
    return field(default=default, metadata={"help": text})


@dataclass(frozen=True)
class ImitationConfig:
    """Settings of one behaviour-cloning run (see the module docstring)."""

    noise: float = _help("probability that a decision executes a random move (DART)", 0.1)
    epochs: int = _help("passes over the demonstrations", 8)
    batch_size: int = _help("decisions per gradient step", 64)
    learning_rate: float = _help("Adam learning rate of the fit", 5e-4)
    value_weight: float = _help("weight of the value error against the cross-entropy", 0.5)
    student_share: float = _help(
        "with a student (--init-from): probability that a decision executes its move", 0.5
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ImitationError(f"imitation setting {f.name}={value!r} must be a number")
            if isinstance(f.default, int) and (not float(value).is_integer() or value < 1):
                raise ImitationError(
                    f"imitation setting {f.name}={value!r} must be a whole number >= 1"
                )
            if not math.isfinite(value) or value < 0:
                raise ImitationError(
                    f"imitation setting {f.name}={value!r} must be finite and >= 0"
                )
        for name in ("noise", "student_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ImitationError(
                    f"imitation setting {name}={getattr(self, name)!r} must be in [0, 1]"
                )

    def replace(self, **overrides: Any) -> ImitationConfig:
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ImitationError(
                f"unknown imitation setting {unknown[0]!r}; known: {', '.join(sorted(known))}"
            )
        return dataclasses.replace(self, **overrides)


@dataclass
class Demonstrations:
    """Decisions of teacher episodes: the learner's inputs and the teacher's moves."""

    images: np.ndarray  # (N, C, H, W) uint8, the channels the learner sees
    motion: np.ndarray | None  # (N, 36) float32 (jerk)
    actions: np.ndarray  # (N, 6) int64 category indices of the teacher's moves
    returns: np.ndarray  # (N,) float32 discounted return from each decision
    episodes: int
    frames: int
    teacher_extrinsic: float  # mean r_e per frame of the demonstrations

    def __len__(self) -> int:
        return len(self.actions)


def _episode(job: tuple) -> dict[str, Any]:
    """One teacher episode (run in a worker process): its decisions as arrays."""
    algorithm, seed, scene_dict, config_dict, planner_settings, noise, frames = job[:7]
    student_path, student_share = job[7:]
    from multicam_policy.checkpoint import agent_from_checkpoint, load_checkpoint
    from multicam_policy.models import actions_to_moves, sample_actions
    from multicam_policy.planner import load_planner
    from multicam_sim.config import SceneConfig
    from multicam_sim.simulation import Simulation

    torch.set_num_threads(1)
    scene = SceneConfig.from_dict(scene_dict)
    config = TrainingConfig.from_dict(config_dict)
    layout = observation_layout(algorithm)
    teacher = load_planner(seed, scene, planner_settings)
    if teacher.settings.decision_interval != config.action_repeat:
        raise ImitationError(
            f"the planner decides every {teacher.settings.decision_interval} frames but "
            f"{algorithm} every {config.action_repeat} (action_repeat): they must agree"
        )
    student = None
    if student_path is not None:
        student = agent_from_checkpoint(load_checkpoint(student_path, algorithm=algorithm)).policy
        student.eval()
    generator = torch.Generator().manual_seed(seed)
    simulation = Simulation(scene, seed, motion_penalty=algorithm == "jerk")
    rng = np.random.default_rng(seed)
    frame = simulation.reset()
    teacher.reset()
    images, motions, labels, rewards = [], [], [], []
    executed = np.zeros(6, dtype=np.int64)
    for t in range(frames - 1):
        move = np.asarray(teacher.act(simulation.observation("scene", frame)), dtype=np.int64)
        if t % config.action_repeat == 0:
            main, motion = observation_to_tensors(
                simulation.observation(layout.kind, frame), layout
            )
            images.append(main[0].numpy())
            motions.append(None if motion is None else motion[0].numpy())
            labels.append(move + 1)
            rewards.append(0.0)
            executed = rng.integers(-1, 2, size=6) if rng.random() < noise else move
            if student is not None and rng.random() < student_share:
                with torch.no_grad():
                    logits, _, _ = student(main, motion)
                executed = actions_to_moves(sample_actions(logits, generator)[0].numpy())
                executed = executed.astype(np.int64)
        elif not np.array_equal(executed, move) and np.array_equal(labels[-1] - 1, executed):
            executed = move  # the teacher stops an axis mid-interval: so does the executed move
        frame = simulation.step(executed)
        rewards[-1] += frame.reward.total
    return {
        "images": np.stack(images),
        "motion": None if motions[0] is None else np.stack(motions),
        "actions": np.stack(labels),
        "rewards": np.asarray(rewards),
        "frames": frames,
    }


def discounted_returns(rewards: np.ndarray, discount: float) -> np.ndarray:
    """Return from each decision to the episode's end, the tail bootstrapped as if the last
    reward went on (an episode end is a time limit, not a terminal state)."""
    returns = np.empty(len(rewards))
    running = rewards[-1] / (1.0 - discount) if discount < 1.0 else 0.0
    for index in range(len(rewards) - 1, -1, -1):
        running = rewards[index] + discount * running
        returns[index] = running
    return returns


def collect(
    algorithm: str,
    episodes: int,
    *,
    run_seed: int,
    config: TrainingConfig,
    scene_config: dict[str, Any],
    planner_settings: dict[str, Any] | None,
    noise: float,
    workers: int,
    student: Path | None = None,
    student_share: float = 0.0,
    progress: bool = True,
) -> Demonstrations:
    """Run ``episodes`` teacher episodes on training sequences, ``workers`` at a time
    (with ``student``, a share of the decisions are the student's: DAgger)."""
    frames = config.episode_frames
    jobs = [
        (
            algorithm,
            training_seed(run_seed, index % workers, index // workers),
            scene_config,
            config.to_dict(),
            planner_settings or {},
            noise,
            frames,
            None if student is None else str(student),
            student_share,
        )
        for index in range(episodes)
    ]
    parts = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        results = pool.map(_episode, jobs)
        for part in tqdm(
            results, total=episodes, desc="demonstrations", unit="episode", disable=not progress
        ):
            parts.append(part)
    images = np.concatenate([p["images"] for p in parts])
    motion = None if parts[0]["motion"] is None else np.concatenate([p["motion"] for p in parts])
    returns = np.concatenate([discounted_returns(p["rewards"], config.discount) for p in parts])
    reward_frames = sum(p["frames"] - 1 for p in parts)
    return Demonstrations(
        images=images,
        motion=motion,
        actions=np.concatenate([p["actions"] for p in parts]),
        returns=returns.astype(np.float32),
        episodes=episodes,
        frames=sum(p["frames"] for p in parts),
        teacher_extrinsic=float(sum(p["rewards"].sum() for p in parts) / reward_frames),
    )


def fit(
    agent: CuriosityAgent,
    data: Demonstrations,
    settings: ImitationConfig,
    seed: int,
    progress: bool = True,
) -> list[dict[str, float]]:
    """Fit the actor-critic to the demonstrations; one statistics row per epoch."""
    policy = agent.policy
    optimizer = torch.optim.Adam(policy.parameters(), lr=settings.learning_rate)
    generator = torch.Generator().manual_seed(seed)
    images = torch.from_numpy(data.images)
    motion = None if data.motion is None else torch.from_numpy(data.motion)
    actions = torch.from_numpy(data.actions)
    returns = torch.from_numpy(data.returns)
    rows = []
    for epoch in range(settings.epochs):
        order = torch.randperm(len(data), generator=generator)
        totals = {"cross_entropy": 0.0, "value_error": 0.0, "accuracy": 0.0, "moves_recalled": 0.0}
        moves_seen = 0
        batches = range(0, len(order), settings.batch_size)
        for start in tqdm(
            batches,
            desc=f"cloning epoch {epoch + 1}/{settings.epochs}",
            unit="batch",
            disable=not progress,
            leave=False,
        ):
            index = order[start : start + settings.batch_size]
            logits, values, _ = policy(images[index], None if motion is None else motion[index])
            target = actions[index]
            cross_entropy = torch.nn.functional.cross_entropy(
                logits.reshape(-1, CHOICES), target.reshape(-1), reduction="sum"
            ) / len(index)
            value_error = 0.5 * (values - returns[index]).pow(2).mean()
            loss = cross_entropy + settings.value_weight * value_error
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            with torch.no_grad():
                predicted = logits.argmax(dim=-1)
                moving = target != 1
                totals["cross_entropy"] += cross_entropy.item() * len(index)
                totals["value_error"] += value_error.item() * len(index)
                totals["accuracy"] += (predicted == target).float().mean().item() * len(index)
                totals["moves_recalled"] += (predicted[moving] == target[moving]).sum().item()
                moves_seen += int(moving.sum())
        row = {k: v / len(data) for k, v in totals.items()}
        row["moves_recalled"] = totals["moves_recalled"] / max(moves_seen, 1)
        row["epoch"] = epoch + 1
        rows.append(row)
        print(
            f"epoch {epoch + 1}: cross-entropy {row['cross_entropy']:.4f} per decision, "
            f"value error {row['value_error']:.4f}, axis accuracy {row['accuracy']:.4f}, "
            f"moves recalled {row['moves_recalled']:.3f}",
            file=sys.stderr,
        )
    return rows


def imitate(
    algorithm: str,
    teacher: str,
    *,
    frames: int,
    out_dir: str | Path,
    seed: int = 0,
    workers: int = 2,
    config: TrainingConfig | None = None,
    scene_config: dict[str, Any] | None = None,
    settings: ImitationConfig | None = None,
    planner_settings: dict[str, Any] | None = None,
    student: str | Path | None = None,
    command: str | None = None,
    progress: bool = True,
) -> Path:
    """Clone ``teacher`` into ``algorithm``'s network; returns ``<out_dir>/<algorithm>.pt``.

    Args:
        frames: demonstration frames (whole episodes of ``config.episode_frames``).
        seed: run seed: the training sequences and the fit's shuffling and initial weights.
        student: a checkpoint of ``algorithm`` (an earlier clone) whose weights start the
            fit and which acts on ``settings.student_share`` of the decisions (DAgger).

    Raises:
        ImitationError: an unknown teacher, a bad setting, or an existing checkpoint.
        TrainingConfigError: ``algorithm`` is not a learned one.
    """
    from multicam_policy.planner import PlannerConfig
    from multicam_sim.config import SceneConfig

    if teacher not in TEACHERS:
        raise ImitationError(f"unknown teacher {teacher!r}; choose one of {', '.join(TEACHERS)}")
    config = config or default_config(algorithm)
    settings = settings or ImitationConfig()
    scene_config = scene_config or SceneConfig().to_dict()
    planner = PlannerConfig().with_overrides(planner_settings or {})
    if frames < 1 or workers < 1 or seed < 0:
        raise ImitationError(
            f"frames and workers must be >= 1 and seed >= 0, got {frames}, {workers}, {seed}"
        )
    path = Path(out_dir) / f"{algorithm}.pt"
    if path.exists():
        raise ImitationError(f"{path} exists: choose another --out")
    episodes = max(1, math.ceil(frames / config.episode_frames))
    started = time.monotonic()
    torch.set_num_threads(1)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        agent = CuriosityAgent(observation_layout(algorithm), config)
    source_info = None
    if student is not None:
        from multicam_policy.checkpoint import file_sha256, load_checkpoint, warm_start

        student = Path(student)
        source = load_checkpoint(student, algorithm=algorithm)
        warm_start(agent, source)
        source_info = {
            "path": str(student),
            "sha256": file_sha256(student),
            "episodes": source.run.get("imitation", {}).get("episodes"),
            "command": source.run.get("command", ""),
        }
    data = collect(
        algorithm,
        episodes,
        run_seed=seed,
        config=config,
        scene_config=scene_config,
        planner_settings=planner.to_dict(),
        noise=settings.noise,
        workers=workers,
        student=student,
        student_share=settings.student_share if student is not None else 0.0,
        progress=progress,
    )
    collected = time.monotonic()
    torch.set_num_threads(workers)
    rows = fit(agent, data, settings, seed, progress=progress)
    run = {
        "workers": workers,
        "seed": seed,
        "frames": data.frames,
        "imitation": {
            "teacher": teacher,
            "planner_settings": planner.to_dict(),
            "settings": dataclasses.asdict(settings),
            "episodes": data.episodes,
            "decisions": len(data),
            "teacher_r_e_per_frame": data.teacher_extrinsic,
            "moves_fraction": float((data.actions != 1).mean()),
            "epochs": rows,
            "collect_s": round(collected - started, 1),
            "fit_s": round(time.monotonic() - collected, 1),
        },
    }
    if command:
        run["command"] = command
    if source_info is not None:
        run["init_from"] = source_info
    checkpoint = Checkpoint(
        algorithm=algorithm,
        training_config=config,
        scene_config=scene_config,
        frames=0,
        model_state={k: v.clone() for k, v in agent.state_dict().items()},
        optimizer_state=None,
        run=run,
    )
    return save_checkpoint(path, checkpoint)


__all__ = [
    "Demonstrations",
    "ImitationConfig",
    "ImitationError",
    "TEACHERS",
    "TrainingConfigError",
    "collect",
    "discounted_returns",
    "fit",
    "imitate",
]
