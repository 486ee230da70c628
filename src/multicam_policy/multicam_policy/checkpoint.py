"""Policy checkpoints: save, load and check them against what the caller expects.

A checkpoint is a ``torch.save`` dict (loaded with ``weights_only=True``) holding the
algorithm, the observation layout, the scene config and training config it was trained
with, the number of frames trained, the agent's weights (actor-critic and ICM), the shared
Adam's state (for ``--resume``) and how the run was started. Loading checks the algorithm,
the layout and the configs and raises :class:`CheckpointError` naming what differs.

Two kinds share the format: a *training-run* checkpoint (what ``multicam train`` writes:
everything above) and an *inference* checkpoint, exported from one by
:func:`export_inference_checkpoint` (``multicam checkpoint export``): the same weights bit
for bit, configs, frames and run record, no optimizer state (a third of the size). An
inference checkpoint evaluates, selects and warm-starts (``--init-from``) like the other;
resuming training from it is refused (:class:`InferenceCheckpointError`): a continued run
with fresh Adam moments would not be the run its frame count says.
The shipped checkpoints are inference checkpoints, package data:
``multicam_policy/checkpoints/<algorithm>.pt``.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from multicam_policy.config import (
    PENALISED_ALGORITHM,
    TrainingConfig,
    TrainingConfigError,
    config_from_dict,
)
from multicam_policy.errors import MulticamPolicyError
from multicam_policy.icm import CuriosityAgent
from multicam_policy.models import observation_layout

FORMAT = "multicam-policy-checkpoint"
VERSION = 1
MAX_BYTES = 20 * 1024 * 1024
SHIPPED_DIR = Path(__file__).resolve().parent / "checkpoints"
# Scene parameters that do not change what a policy sees or is rewarded for.
_SCENE_KEYS_IGNORED = ("frames",)


class CheckpointError(MulticamPolicyError, ValueError):
    """A checkpoint is missing, unreadable, too large or does not match what was asked for."""


class InferenceCheckpointError(CheckpointError):
    """An inference checkpoint (no optimizer state) was asked for what needs a training run's."""


@dataclass
class Checkpoint:
    """The contents of a checkpoint file."""

    algorithm: str
    training_config: TrainingConfig
    scene_config: dict[str, Any] | None
    frames: int
    model_state: dict[str, torch.Tensor]
    optimizer_state: dict[str, Any] | None = None
    run: dict[str, Any] = field(default_factory=dict)
    observation_layout: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.observation_layout:
            self.observation_layout = observation_layout(self.algorithm).to_dict()

    @property
    def inference_only(self) -> bool:
        """No optimizer state: weights and configs for inference (an exported checkpoint)."""
        return self.optimizer_state is None


def shipped_checkpoint_path(algorithm: str) -> Path:
    """Where the shipped checkpoint of ``algorithm`` lives (it may not exist)."""
    return SHIPPED_DIR / f"{algorithm}.pt"


def save_checkpoint(path: str | os.PathLike, checkpoint: Checkpoint) -> Path:
    """Write ``checkpoint`` atomically (temporary file + rename) and return its path.

    Raises:
        CheckpointError: the file would exceed 20 MB.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "algorithm": checkpoint.algorithm,
        "observation_layout": checkpoint.observation_layout,
        "scene_config": checkpoint.scene_config,
        "training_config": checkpoint.training_config.to_dict(),
        "frames": int(checkpoint.frames),
        "model": checkpoint.model_state,
        "optimizer": checkpoint.optimizer_state,
        "run": checkpoint.run,
        "torch_version": str(torch.__version__),
    }
    temporary = path.with_name(path.name + ".tmp")
    torch.save(payload, temporary)
    size = temporary.stat().st_size
    if size > MAX_BYTES:
        temporary.unlink()
        raise CheckpointError(f"checkpoint {path} would be {size / 2**20:.1f} MB (> 20 MB)")
    os.replace(temporary, path)
    return path


def _differences(
    expected: dict[str, Any], found: dict[str, Any], ignored: tuple[str, ...] = ()
) -> list[str]:
    keys = sorted((set(expected) | set(found)) - set(ignored))
    return [
        f"{key}: expected {expected.get(key)!r}, checkpoint has {found.get(key)!r}"
        for key in keys
        if expected.get(key) != found.get(key)
    ]


def scene_keys_ignored(algorithm: str) -> tuple[str, ...]:
    """Scene-config fields a checkpoint of ``algorithm`` does not depend on.

    The episode length never matters; kappa_m (``motion_penalty_scale``) enters the
    reward of the penalised algorithm (jerk) only.
    """
    if algorithm == PENALISED_ALGORITHM:
        return _SCENE_KEYS_IGNORED
    return (*_SCENE_KEYS_IGNORED, "motion_penalty_scale")


def load_checkpoint(
    path: str | os.PathLike,
    algorithm: str | None = None,
    scene_config: Any = None,
    training_config: TrainingConfig | None = None,
) -> Checkpoint:
    """Read a checkpoint and check it against what the caller expects.

    Args:
        path: the ``.pt`` file.
        algorithm: if given, the checkpoint must be of this algorithm (and its layout).
        scene_config: if given (a ``SceneConfig`` or dict), the checkpoint's scene config
            must equal it (the episode length ``frames`` excepted, and kappa_m
            ``motion_penalty_scale`` for every algorithm but jerk, whose reward alone has it).
        training_config: if given, the checkpoint's training config must equal it.

    Raises:
        CheckpointError: the file is missing or not a multicam checkpoint, or it differs
            from what was asked for (the message names every difference).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise CheckpointError(f"{path} is not a readable checkpoint: {error}") from error
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a multicam policy checkpoint")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{path} has checkpoint version {payload.get('version')}, expected {VERSION}"
        )
    found = payload["algorithm"]
    if algorithm is not None and found != algorithm:
        raise CheckpointError(
            f"{path} is a checkpoint of algorithm {found!r}, not {algorithm!r}; "
            f"pass the {algorithm} checkpoint or --algorithm {found}"
        )
    try:
        config = config_from_dict(found, payload["training_config"])
    except TrainingConfigError as error:
        raise CheckpointError(f"{path} has an invalid training config: {error}") from error
    layout = observation_layout(found).to_dict()
    problems = _differences(layout, payload["observation_layout"])
    if problems:
        raise CheckpointError(f"{path} observation layout differs: " + "; ".join(problems))
    if training_config is not None:
        problems = _differences(training_config.to_dict(), config.to_dict())
        if problems:
            raise CheckpointError(f"{path} training config differs: " + "; ".join(problems))
    if scene_config is not None and payload["scene_config"] is not None:
        expected = scene_config if isinstance(scene_config, dict) else scene_config.to_dict()
        problems = _differences(expected, payload["scene_config"], scene_keys_ignored(found))
        if problems:
            raise CheckpointError(
                f"{path} was trained on another scene config: " + "; ".join(problems)
            )
    return Checkpoint(
        algorithm=found,
        training_config=config,
        scene_config=payload["scene_config"],
        frames=int(payload["frames"]),
        model_state=payload["model"],
        optimizer_state=payload.get("optimizer"),
        run=payload.get("run") or {},
        observation_layout=payload["observation_layout"],
    )


def agent_from_checkpoint(checkpoint: Checkpoint) -> CuriosityAgent:
    """Build the agent a checkpoint describes and load its weights.

    Raises:
        CheckpointError: the weights do not fit the network the config describes.
    """
    agent = CuriosityAgent(observation_layout(checkpoint.algorithm), checkpoint.training_config)
    try:
        agent.load_state_dict(checkpoint.model_state)
    except RuntimeError as error:
        raise CheckpointError(
            f"weights of the {checkpoint.algorithm} checkpoint do not fit its network: {error}"
        ) from error
    return agent


def warm_start(agent: CuriosityAgent, source: Checkpoint) -> list[str]:
    """Load the weights of ``source`` (possibly another algorithm) into a fresh ``agent``.

    Every tensor of ``agent`` must exist in ``source``. One with the same shape is copied.
    One that is wider in its input dimension (dim 1) — the first body layer of jerk, which
    also reads its 36 move-history inputs, warm-started from c3 — gets the source's columns
    and zeros for the new ones, so the warm-started network starts out computing exactly
    what the source did. Anything else is an error.

    Returns:
        The names of the widened tensors.

    Raises:
        CheckpointError: a tensor is missing from ``source`` or its shape cannot be
            carried over (another encoder, hidden width or input kind).
    """
    target = agent.state_dict()
    widened, problems = [], []
    for name, tensor in target.items():
        found = source.model_state.get(name)
        if found is None:
            problems.append(f"{name} is missing")
        elif found.shape == tensor.shape:
            continue
        elif (
            found.dim() == tensor.dim() >= 2
            and found.shape[0] == tensor.shape[0]
            and found.shape[2:] == tensor.shape[2:]
            and found.shape[1] < tensor.shape[1]
        ):
            widened.append(name)
        else:
            problems.append(f"{name}: {tuple(found.shape)} does not fit {tuple(tensor.shape)}")
    if problems:
        raise CheckpointError(
            f"cannot warm-start {agent.layout.algorithm} from the {source.algorithm} "
            "checkpoint: " + "; ".join(problems)
        )
    state = {}
    for name, tensor in target.items():
        found = source.model_state[name]
        if name in widened:
            grown = torch.zeros_like(tensor)
            grown[:, : found.shape[1]] = found
            found = grown
        state[name] = found.clone()
    agent.load_state_dict(state)
    return widened


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of a file, hex (how run records name the checkpoint they came from)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def export_inference_checkpoint(source: str | os.PathLike, destination: str | os.PathLike) -> Path:
    """Write the inference checkpoint of a training-run checkpoint.

    The weights are copied bit for bit, with the configs, frames and run record; the
    optimizer state is left out. The run record gains ``exported_from``: the source's
    path, SHA-256 and whether it held optimizer state, so the file traces back to the
    training run. ``destination`` may be ``source`` (the file is replaced atomically).

    Returns:
        The path written.

    Raises:
        CheckpointError: ``source`` is missing, not a checkpoint, or has no optimizer
            state (:class:`InferenceCheckpointError`: it is already an inference one).
    """
    source, destination = Path(source), Path(destination)
    checkpoint = load_checkpoint(source)
    if checkpoint.inference_only:
        raise InferenceCheckpointError(
            f"{source} holds no optimizer state: it is an inference checkpoint already "
            "(export from the training-run checkpoint it came from)"
        )
    exported_from = {"path": str(source), "sha256": file_sha256(source)}
    run = {**checkpoint.run, "exported_from": exported_from}
    lean = replace(checkpoint, optimizer_state=None, run=run)
    return save_checkpoint(destination, lean)


def require_training_state(checkpoint: Checkpoint, path: str | os.PathLike) -> Checkpoint:
    """``checkpoint`` if it holds optimizer state (it can be resumed), else an error.

    Raises:
        InferenceCheckpointError: naming ``path``, where it was exported from (when
            recorded) and the way to start from its weights instead (``--init-from``).
    """
    if not checkpoint.inference_only:
        return checkpoint
    source = checkpoint.run.get("exported_from", {}).get("path")
    origin = f" ({source})" if source else ""
    raise InferenceCheckpointError(
        f"{path} is an inference checkpoint (weights and configs, no Adam moments): "
        f"--resume needs the training-run checkpoint it was exported from{origin}; "
        f"to start a new run from its weights (fresh Adam, frames from 0) use --init-from {path}"
    )
