"""Train-sweep's task: the training of one grid point (``multicam train-sweep``), and the
``multicam train`` command line that reproduces a training (recorded in its checkpoint).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the policy package is imported when a training runs, not at start-up
    from multicam_policy.train import TrainSpec


def train_point(algorithm: str, point_dir: Path, scene: dict, flags: dict) -> tuple[int, bool]:
    """Train one grid point (a Ray task with ``--ray``); (frames reached, interrupted).

    A checkpoint with the frames asked for is kept as it is; a shorter one is resumed.
    """
    from multicam_policy.checkpoint import load_checkpoint
    from multicam_policy.config import default_config
    from multicam_policy.train import train
    from multicam_sim.config import SceneConfig

    overrides = flags["set"]
    config = default_config(algorithm).replace(**overrides) if overrides else None
    target = flags["frames"] or (config or default_config(algorithm)).default_frames
    checkpoint = point_dir / f"{algorithm}.pt"
    resume = checkpoint.exists()
    if resume:
        frames = load_checkpoint(checkpoint, algorithm=algorithm).frames
        if frames >= target:
            print(f"{checkpoint}: {frames} frames, trained", flush=True)
            return frames, False
    result = train(
        algorithm,
        workers=flags["workers"],
        frames=target,
        seed=flags["seed"],
        out_dir=point_dir,
        resume=resume,
        config=None if resume else config,
        scene_config=None if resume else SceneConfig().replace(**scene).to_dict(),
        progress=flags["progress"],
        init_from=None if resume else flags["init_from"],
        snapshot_every=flags["snapshot_every"],
        command_line=command_line,
    )
    return result.frames, result.interrupted


def command_line(spec: TrainSpec) -> str:
    """The ``multicam train`` command line that reproduces a resolved run: its flags (the
    frames are the total to reach) and a ``--set`` / ``--scene`` for each value that
    differs from the defaults; with ``--resume``, no overrides (the checkpoint's configs)."""
    from multicam_policy.config import default_config
    from multicam_policy.train import default_scene_config

    words = [
        f"multicam train {spec.algorithm} --workers {spec.workers} --frames {spec.frames} "
        f"--seed {spec.seed}"
    ]
    if spec.snapshot_every:
        words.append(f"--snapshot-every {spec.snapshot_every}")
    if spec.resume:
        return " ".join([*words, "--resume"])
    if spec.init_from is not None:
        words.append(f"--init-from {spec.init_from}")
    defaults = default_config(spec.algorithm).to_dict()
    words += [f"--set {k}={v}" for k, v in spec.config.to_dict().items() if defaults.get(k) != v]
    if spec.scene_config:
        scene_defaults = default_scene_config() or {}
        words += [
            f"--scene {k}={v}" for k, v in spec.scene_config.items() if scene_defaults.get(k) != v
        ]
    return " ".join(words)
