"""``multicam select``: pick among checkpoints by the reward they earn off the Table I seeds.

Training keeps only its latest checkpoint unless ``--snapshot-every`` is given; a run can
pass through a better state than the one it ends in. ``select`` runs each candidate
in-process on selection sequences and ranks them by r_e per frame, the quantity training
maximises (for jerk with its motion penalty). The default sequences are the check seeds
of docs/training.md: 2003 and 2004 (early training episodes of worker 0, each seen once
among hundreds) and 902 (never trained on). The Table I seeds 1000-1010 are refused. M_V
and M_R are printed alongside but do not decide. ``--copy-best`` copies the winner.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from multicam_bringup.commands.common import sha256_file, write_json
from multicam_bringup.commands.train import LEARNED
from multicam_sim.reward import REWARD_TERMS

SELECTION_SEEDS = (2003, 2004, 902)
TABLE_SEEDS = range(1000, 1011)
# What mean_terms returns: the reward terms (their "total" is r_e, the ranking key), M_V, M_R.
COLUMNS = (*REWARD_TERMS[:-1], "r_e", "M_V", "M_R")
R_E = REWARD_TERMS.index("total")


def mean_terms(
    make: Callable[[int], object],
    seeds: Sequence[int],
    frames: int | None = None,
    bar=None,
    config=None,
) -> np.ndarray:
    """Mean over ``seeds`` of the per-frame reward terms (REWARD_TERMS), then M_V and M_R.

    ``make(seed)`` builds the policy for one sequence; ``bar`` (tqdm) advances per seed;
    ``config`` is the scene config (default: the default ``SceneConfig``).
    """
    from multicam_metrics.summary import summarise
    from multicam_sim.episode import run_episode

    rows = []
    for seed in seeds:
        record = run_episode(make(seed), seed, frames, config=config)
        visual = summarise(record)["visual"]
        rows.append([*record.reward.mean(axis=0), visual["M_V"], visual["M_R"]])
        if bar is not None:
            bar.update(1)
    return np.mean(rows, axis=0)


def candidates(paths: Sequence[str]) -> list[Path]:
    """The checkpoint files named, a folder standing for the ``*.pt`` files in it (sorted).

    Raises:
        ValueError: a path is missing or a folder holds no checkpoint.
    """
    found: list[Path] = []
    for name in paths:
        path = Path(name)
        if path.is_dir():
            inside = sorted(path.glob("*.pt"))
            if not inside:
                raise ValueError(f"{path} holds no .pt checkpoint")
            found += inside
        elif path.is_file():
            found.append(path)
        else:
            raise ValueError(f"no checkpoint at {path}")
    return list(dict.fromkeys(found))


def common_scene(algorithm: str, paths: Sequence[Path]):
    """The scene config all candidates were trained on, and each one's trained frames.

    Checked before any episode runs.

    Rewards are only comparable on one scene (kappa_m above all), so candidates trained on
    different ones are refused rather than ranked.

    Raises:
        CheckpointError: a file is not a checkpoint of ``algorithm``.
        ValueError: the candidates were trained on different scene configs.
    """
    from multicam_policy.checkpoint import load_checkpoint
    from multicam_sim.config import SceneConfig

    scenes, frames = {}, {}
    for path in paths:
        checkpoint = load_checkpoint(path, algorithm=algorithm)
        frames[path] = checkpoint.frames
        scene = SceneConfig.from_dict(checkpoint.scene_config or {})
        scenes[path] = scene.replace(frames=SceneConfig().frames)  # the length does not matter
    first = next(iter(scenes.values()))
    others = [str(path) for path, scene in scenes.items() if scene != first]
    if others:
        raise ValueError(
            f"{', '.join(others)} trained on another scene config than {paths[0]}; "
            "rewards on different scenes (kappa_m) do not rank"
        )
    return first, frames


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "select",
        help="rank checkpoints (training snapshots) by r_e on selection sequences",
        description="Run each checkpoint of ALGO in-process on selection sequences outside "
        "Table I and rank them by extrinsic reward per frame (what training maximises). "
        "Give the shipped checkpoint as a candidate to compare against it.",
    )
    parser.add_argument(
        "algorithm", choices=LEARNED, metavar="ALGO", help="one of " + ", ".join(LEARNED)
    )
    parser.add_argument(
        "checkpoints", nargs="+", metavar="CKPT",
        help="checkpoint files, or folders of them (e.g. runs/train/c3_snapshots)",
    )  # fmt: skip
    parser.add_argument(
        "--seeds", nargs="+", type=int, default=list(SELECTION_SEEDS), metavar="SEED",
        help="selection sequences (default: %(default)s); 1000-1010 (Table I) are refused",
    )  # fmt: skip
    parser.add_argument(
        "--frames", type=int, default=None, help="frames per sequence (default: all 1000)"
    )
    parser.add_argument("--copy-best", default=None, metavar="PATH", help="copy the winner here")
    parser.add_argument("--json", default=None, metavar="FILE", help="write the ranking here")
    parser.add_argument(
        "--plot", default=None, metavar="PNG",
        help="plot r_e and M_R of every candidate against its training frames",
    )  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from multicam_policy.algorithms import make_policy
    from multicam_policy.checkpoint import CheckpointError
    from multicam_sim.config import ConfigError

    try:
        table = sorted(set(args.seeds) & set(TABLE_SEEDS))
        if table:
            raise ValueError(
                f"seeds {table} are Table I sequences (1000-1010); selecting on them would "
                "tune the policy to its evaluation"
            )
        paths = candidates(args.checkpoints)
        scene, trained = common_scene(args.algorithm, paths)
        rows = {}
        with tqdm(
            total=len(paths) * len(args.seeds), unit="episode", disable=args.quiet,
            desc=f"select {args.algorithm}",
        ) as bar:  # fmt: skip
            for path in paths:
                rows[path] = mean_terms(
                    lambda seed, p=path: make_policy(
                        args.algorithm, seed, checkpoint=p, config=scene
                    ),
                    args.seeds,
                    args.frames,
                    bar,
                    scene,
                )
    except (CheckpointError, ConfigError, ValueError, OSError) as error:
        print(f"multicam select: {error}", file=sys.stderr)
        return 2
    ranking = sorted(paths, key=lambda p: -rows[p][R_E])
    width = max(len(str(p)) for p in paths)
    print(f"{args.algorithm}: seeds {args.seeds}, means per frame, best r_e first")
    print(f"{'checkpoint':<{width}}  " + "  ".join(f"{c:>12}" for c in COLUMNS))
    for path in ranking:
        print(f"{str(path):<{width}}  " + "  ".join(f"{v:12.4f}" for v in rows[path]))
    best = ranking[0]
    print(f"best: {best} (r_e {rows[best][R_E]:.4f})")
    if args.copy_best:
        target = Path(args.copy_best)
        if not (target.exists() and target.resolve() == best.resolve()):
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(best, target)
            print(f"copied {best} -> {target}")
    if args.json:
        payload = {
            "algorithm": args.algorithm,
            "seeds": list(args.seeds),
            "frames": args.frames,
            "best": str(best),
            "ranking": [
                {
                    "checkpoint": str(path),
                    "sha256": sha256_file(path),
                    "frames": trained[path],
                    **{c: float(v) for c, v in zip(COLUMNS, rows[path], strict=True)},
                }
                for path in ranking
            ],
        }
        print(f"wrote {write_json(args.json, payload)}")
    if args.plot:
        print(f"wrote {plot_ranking(args.algorithm, args.seeds, rows, trained, best, args.plot)}")
    return 0


def plot_ranking(algorithm, seeds, rows, trained, best, png) -> Path:
    """r_e and M_R per frame of each candidate against its trained frames; best circled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = sorted(rows, key=lambda p: (trained[p], str(p)))
    frames = [trained[p] / 1e3 for p in order]
    figure, axes = plt.subplots(1, 2, figsize=(10, 3.2))
    for axis, column in zip(axes, ("r_e", "M_R"), strict=True):
        index = COLUMNS.index(column)
        axis.plot(frames, [rows[p][index] for p in order], "o-", markersize=4)
        axis.plot(
            [trained[best] / 1e3], [rows[best][index]], "o", markersize=11,
            markerfacecolor="none", markeredgecolor="tab:red", label=f"best r_e: {best.name}",
        )  # fmt: skip
        axis.set_xlabel("training frames (thousands)")
        axis.set_title(f"{column} per frame, seeds {', '.join(map(str, seeds))}", fontsize=9)
    axes[0].legend(fontsize=7)
    figure.suptitle(f"multicam select {algorithm}: candidates ranked by r_e")
    figure.tight_layout()
    path = Path(png)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path
