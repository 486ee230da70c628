"""``multicam select``: pick among checkpoints by the reward they earn off the Table I seeds.

Training keeps only its latest checkpoint unless ``--snapshot-every`` is given; a run can
pass through a better state than the one it ends in. ``select`` runs each candidate
in-process on selection sequences and ranks them by r_e per frame, the quantity training
maximises (for jerk with its motion penalty). The default sequences are the check seeds
of docs/training.md: 2003 and 2004 (early training episodes of worker 0, each seen once
among hundreds) and 902 (never trained on). The Table I seeds 1000-1010 are refused. M_V
and M_R are printed alongside but do not decide. ``--copy-best`` copies the winner.

``--rule settle`` is A_J's shipping rule (docs/training.md): the highest M_V + 1.5 M_R
(the planner's score) among the candidates whose every camera reverses at most 0.5 times a
second, moves with a path efficiency of at least 0.5 and whose M_J keeps the limit below.
``--rule smooth`` was the round-5 rule: the highest M_R among the
candidates whose M_J is at most ``--max-jerk-fraction`` (0.4) of a reference's M_J on the
same seeds (``--jerk-reference``, default the shipped c3) and whose path is at least
``--min-path-mm`` (20) for every camera, 10 of them after frame 200
(``--min-late-path-mm``: it still moves). It ranks by penalty-free metrics, so candidates
trained with different kappa_m compete; their scenes may differ in kappa_m only.

``train-sweep`` reuses the rules, the candidates' common scene and the ranking plot from
here.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from multicam_bringup.commands.common import add_learned_algorithm_argument, sha256_file, write_json
from multicam_bringup.distributed import add_ray_argument
from multicam_common.errors import EXIT_ERROR
from multicam_common.names import REWARD_TERMS, REWARD_TOTAL_COLUMN

SELECTION_SEEDS = (2003, 2004, 902)
TABLE_SEEDS = range(1000, 1011)
# What mean_terms returns: the reward terms (their "total" is r_e, the ranking key), M_V,
# M_R, M_J (all cameras) and each camera's path in mm.
PATH_COLUMNS = ("path_mm_camera1", "path_mm_camera2", "path_mm_camera3")
LATE_PATH_COLUMNS = tuple(f"late_{name}" for name in PATH_COLUMNS)  # after frame 200
# The settle rule's: the most reversals per second of any camera and the lowest path
# efficiency of any camera that moved with purpose (1 when none did).
QUALITY_COLUMNS = ("max_reversals_per_s", "min_path_efficiency")
COLUMNS = (
    *REWARD_TERMS[:-1],
    "r_e",
    "M_V",
    "M_R",
    "M_J",
    *PATH_COLUMNS,
    *LATE_PATH_COLUMNS,
    *QUALITY_COLUMNS,
)
R_E = REWARD_TOTAL_COLUMN
RULES = ("r_e", "smooth", "settle")
MAX_REVERSALS_PER_S = 0.5
MIN_PATH_EFFICIENCY = 0.5
MAX_JERK_FRACTION = 0.4
MIN_PATH_MM = 20.0
MIN_LATE_PATH_MM = 10.0


def mean_terms(
    make: Callable[[int], object],
    seeds: Sequence[int],
    frames: int | None = None,
    bar=None,
    config=None,
) -> np.ndarray:
    """Mean over ``seeds`` of the per-frame reward terms (REWARD_TERMS), then M_V, M_R,
    M_J (all cameras), the path of each camera (mm per episode) and its path after frame
    200: :data:`COLUMNS`.

    ``make(seed)`` builds the policy for one sequence; ``bar`` (tqdm) advances per seed;
    ``config`` is the scene config (default: the default ``SceneConfig``).
    """
    rows = []
    for seed in seeds:
        rows.append(_row(make(seed), seed, frames, config))
        if bar is not None:
            bar.update(1)
    return np.mean(rows, axis=0)


def _row(policy, seed: int, frames: int | None, config) -> list[float]:
    """One episode's :data:`COLUMNS`."""
    from multicam_metrics.motion import CAMERA_KEYS
    from multicam_metrics.summary import summarise
    from multicam_sim.episode import run_episode

    record = run_episode(policy, seed, frames, config=config)
    summary = summarise(record)
    visual, motion = summary["visual"], summary["motion"]
    paths = [motion["path_mm"][key] for key in CAMERA_KEYS]
    late = [motion["path_mm_after_frame_200"][key] for key in CAMERA_KEYS]
    efficiency = [motion["path_efficiency"][key] for key in CAMERA_KEYS]
    quality = [
        max(motion["reversals_per_s"][key] for key in CAMERA_KEYS),
        min([value for value in efficiency if value is not None], default=1.0),
    ]
    return (
        [*record.reward.mean(axis=0), visual["M_V"], visual["M_R"], motion["M_J"]["all"]]
        + paths
        + late
        + quality
    )


def episode_row(algorithm: str, checkpoint, seed: int, frames: int | None, config) -> list:
    """:data:`COLUMNS` of one episode of ``checkpoint`` on ``seed`` (a Ray task of
    ``--ray``: everything it needs is in its arguments)."""
    from multicam_policy.algorithms import make_policy

    policy = make_policy(algorithm, seed, checkpoint=checkpoint, config=config)
    return _row(policy, seed, frames, config)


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


def common_scene(algorithm: str, paths: Sequence[Path], ignore: Sequence[str] = ()):
    """Each candidate's scene config and trained frames, once checked to be one scene.

    Checked before any episode runs.

    Rewards are only comparable on one scene (kappa_m above all), so candidates trained on
    different ones are refused rather than ranked. Fields in ``ignore`` may differ (the
    smooth rule ranks by metrics that kappa_m does not enter).

    Raises:
        CheckpointError: a file is not a checkpoint of ``algorithm``.
        ValueError: the candidates were trained on different scene configs.
    """
    from multicam_policy.checkpoint import load_checkpoint, scene_keys_ignored
    from multicam_sim.config import SceneConfig

    scenes, frames = {}, {}
    for path in paths:
        checkpoint = load_checkpoint(path, algorithm=algorithm)
        frames[path] = checkpoint.frames
        scene = SceneConfig.from_dict(checkpoint.scene_config or {})
        scenes[path] = scene.replace(frames=SceneConfig().frames)  # the length does not matter
    ignore = (*ignore, *scene_keys_ignored(algorithm))
    default = SceneConfig()
    compared = {
        path: scene.replace(**{name: getattr(default, name) for name in ignore})
        for path, scene in scenes.items()
    }
    first = next(iter(compared.values()))
    others = [str(path) for path, scene in compared.items() if scene != first]
    if others:
        raise ValueError(
            f"{', '.join(others)} trained on another scene config than {paths[0]}; "
            "rewards on different scenes (kappa_m) do not rank"
        )
    return scenes, frames


def smooth_ranking(
    rows: dict,
    reference_jerk: float,
    max_jerk_fraction: float = MAX_JERK_FRACTION,
    min_path_mm: float = MIN_PATH_MM,
    min_late_path_mm: float = MIN_LATE_PATH_MM,
) -> tuple[list, dict]:
    """A_J's rule: candidates by M_R, highest first, the eligible ones ahead.

    Eligible: M_J <= ``max_jerk_fraction`` * ``reference_jerk``, every camera's path
    >= ``min_path_mm`` and its path after frame 200 >= ``min_late_path_mm`` (it still
    moves). Returns the ranking and, per candidate, why it is not eligible ("" when it is).
    """
    jerk, recon = COLUMNS.index("M_J"), COLUMNS.index("M_R")
    paths = [COLUMNS.index(c) for c in PATH_COLUMNS]
    late_paths = [COLUMNS.index(c) for c in LATE_PATH_COLUMNS]
    reasons = {}
    for key, values in rows.items():
        why = []
        if values[jerk] > max_jerk_fraction * reference_jerk:
            why.append(f"M_J {values[jerk]:.1f} > {max_jerk_fraction:g} x {reference_jerk:.1f}")
        shortest = min(values[i] for i in paths)
        if shortest < min_path_mm:
            why.append(f"path {shortest:.1f} mm < {min_path_mm:g}")
        shortest_late = min(values[i] for i in late_paths)
        if shortest_late < min_late_path_mm:
            why.append(f"path after frame 200 {shortest_late:.1f} mm < {min_late_path_mm:g}")
        reasons[key] = "; ".join(why)
    ranking = sorted(rows, key=lambda k: (bool(reasons[k]), -rows[k][recon]))
    return ranking, reasons


def settle_ranking(
    rows: dict,
    reference_jerk: float,
    max_jerk_fraction: float = MAX_JERK_FRACTION,
    reconstruct_weight: float = 1.5,
) -> tuple[list, dict]:
    """A_J's rule for cameras that settle: candidates by M_V + ``reconstruct_weight`` x M_R
    (the planner's score, default weight), highest first, the eligible ones ahead.

    Eligible: every camera reverses at most 0.5 times a second and moves with a path
    efficiency of at least 0.5 wherever it moves (the means over the seeds), and M_J <=
    ``max_jerk_fraction`` * ``reference_jerk``. Returns the ranking and, per candidate, why
    it is not eligible ("" when it is).
    """
    jerk = COLUMNS.index("M_J")
    visibility, recon = COLUMNS.index("M_V"), COLUMNS.index("M_R")
    reversals, efficiency = (COLUMNS.index(c) for c in QUALITY_COLUMNS)
    reasons = {}
    for key, values in rows.items():
        why = []
        if values[reversals] > MAX_REVERSALS_PER_S:
            why.append(f"{values[reversals]:.2f} reversals/s > {MAX_REVERSALS_PER_S:g}")
        if values[efficiency] < MIN_PATH_EFFICIENCY:
            why.append(f"path efficiency {values[efficiency]:.2f} < {MIN_PATH_EFFICIENCY:g}")
        if values[jerk] > max_jerk_fraction * reference_jerk:
            why.append(f"M_J {values[jerk]:.1f} > {max_jerk_fraction:g} x {reference_jerk:.1f}")
        reasons[key] = "; ".join(why)

    def score(key) -> float:
        return rows[key][visibility] + reconstruct_weight * rows[key][recon]

    ranking = sorted(rows, key=lambda k: (bool(reasons[k]), -score(k)))
    return ranking, reasons


def add_rule_arguments(parser: argparse.ArgumentParser, default_rule: str | None = "r_e") -> None:
    """--rule and the smooth rule's limits (select's, and train-sweep's for each point)."""
    default = {"r_e": "default", None: "default for jerk: smooth, for the others: r_e"}.get(
        default_rule, f"default {default_rule}"
    )
    parser.add_argument(
        "--rule",
        choices=RULES,
        default=default_rule,
        help=f"r_e: highest r_e per frame ({default}); smooth: A_J's round-5 rule, the "
        "highest M_R among candidates within the M_J and path limits below; settle: the "
        "highest M_V + 1.5 M_R (the planner's score) among candidates whose cameras reverse "
        "at most 0.5 times a second, move with a path efficiency >= 0.5 and keep the M_J "
        "limit",
    )
    parser.add_argument(
        "--jerk-reference",
        default=None,
        metavar="CKPT",
        help="smooth rule: the c3 checkpoint whose M_J on the same seeds sets the limit "
        "(default: the shipped c3)",
    )
    parser.add_argument(
        "--max-jerk-fraction",
        type=float,
        default=MAX_JERK_FRACTION,
        metavar="F",
        help="smooth rule: M_J at most F x the reference's (default %(default)s)",
    )
    parser.add_argument(
        "--min-path-mm",
        type=float,
        default=MIN_PATH_MM,
        metavar="MM",
        help="smooth rule: every camera moves at least MM per episode (default %(default)s)",
    )
    parser.add_argument(
        "--min-late-path-mm",
        type=float,
        default=MIN_LATE_PATH_MM,
        metavar="MM",
        help="smooth rule: every camera still moves at least MM after frame 200 "
        "(default %(default)s)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "select",
        help="rank checkpoints (training snapshots) by r_e on selection sequences",
        description="Run each checkpoint of ALGO in-process on selection sequences outside "
        "Table I and rank them by extrinsic reward per frame (what training maximises). "
        "Give the shipped checkpoint as a candidate to compare against it.",
    )
    add_learned_algorithm_argument(parser)
    parser.add_argument(
        "checkpoints",
        nargs="+",
        metavar="CKPT",
        help="checkpoint files, or folders of them (e.g. runs/train/c3_snapshots)",
    )
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=int,
        default=list(SELECTION_SEEDS),
        metavar="SEED",
        help="selection sequences (default: %(default)s); 1000-1010 (Table I) are refused",
    )
    parser.add_argument(
        "--frames", type=int, default=None, help="frames per sequence (default: all 1000)"
    )
    parser.add_argument("--copy-best", default=None, metavar="PATH", help="copy the winner here")
    parser.add_argument("--json", default=None, metavar="FILE", help="write the ranking here")
    parser.add_argument(
        "--plot",
        default=None,
        metavar="PNG",
        help="plot r_e and M_R of every candidate against its training frames",
    )
    add_rule_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_ray_argument(parser)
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
        if not 0 < args.max_jerk_fraction or min(args.min_path_mm, args.min_late_path_mm) < 0:
            raise ValueError(
                "--max-jerk-fraction must be > 0, --min-path-mm and --min-late-path-mm >= 0"
            )
        paths = candidates(args.checkpoints)
        smooth = args.rule in ("smooth", "settle")
        ignore = ("motion_penalty_scale",) if smooth else ()
        scenes, trained = common_scene(args.algorithm, paths, ignore)
        if args.ray is not None:
            rows, reference_jerk = _rows_on_ray(args, paths, scenes)
        else:
            rows = {}
            episodes = (len(paths) + smooth) * len(args.seeds)
            with tqdm(
                total=episodes,
                unit="episode",
                disable=args.quiet,
                desc=f"select {args.algorithm}",
            ) as bar:
                for path in paths:
                    rows[path] = mean_terms(
                        lambda seed, p=path: make_policy(
                            args.algorithm, seed, checkpoint=p, config=scenes[p]
                        ),
                        args.seeds,
                        args.frames,
                        bar,
                        scenes[path],
                    )
                reference_jerk = None
                if smooth:
                    reference = mean_terms(
                        lambda seed: make_policy("c3", seed, checkpoint=args.jerk_reference),
                        args.seeds,
                        args.frames,
                        bar,
                    )
                    reference_jerk = float(reference[COLUMNS.index("M_J")])
    except (CheckpointError, ConfigError, ValueError, OSError, RuntimeError) as error:
        print(f"multicam select: {error}", file=sys.stderr)
        return EXIT_ERROR
    reasons = dict.fromkeys(paths, "")
    if args.rule == "settle":
        ranking, reasons = settle_ranking(rows, reference_jerk, args.max_jerk_fraction)
        key, order = "M_R", "best M_V + 1.5 M_R within the limits first"
    elif smooth:
        ranking, reasons = smooth_ranking(
            rows, reference_jerk, args.max_jerk_fraction, args.min_path_mm, args.min_late_path_mm
        )
        key, order = "M_R", "best M_R within the limits first"
    else:
        ranking = sorted(paths, key=lambda p: -rows[p][R_E])
        key, order = "r_e", "best r_e first"
    width = max(len(str(p)) for p in paths)
    print(f"{args.algorithm}: seeds {args.seeds}, means per frame (path: mm), {order}")
    if args.rule == "settle":
        print(
            f"limits: M_J <= {args.max_jerk_fraction:g} x c3's {reference_jerk:.1f} = "
            f"{args.max_jerk_fraction * reference_jerk:.1f}; every camera <= "
            f"{MAX_REVERSALS_PER_S:g} reversals/s, path efficiency >= {MIN_PATH_EFFICIENCY:g}"
        )
    elif smooth:
        print(
            f"limits: M_J <= {args.max_jerk_fraction:g} x c3's {reference_jerk:.1f} = "
            f"{args.max_jerk_fraction * reference_jerk:.1f}; every camera's path >= "
            f"{args.min_path_mm:g} mm, after frame 200 >= {args.min_late_path_mm:g} mm"
        )
    print(f"{'checkpoint':<{width}}  " + "  ".join(f"{c[:12]:>12}" for c in COLUMNS))
    for path in ranking:
        line = f"{str(path):<{width}}  " + "  ".join(f"{v:12.4f}" for v in rows[path])
        print(line + (f"  out: {reasons[path]}" if reasons[path] else ""))
    best = ranking[0]
    if reasons[best]:
        print(
            f"multicam select: no candidate is within the limits ({reasons[best]})", file=sys.stderr
        )
        return 1
    print(f"best: {best} ({key} {rows[best][COLUMNS.index(key)]:.4f})")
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
            "rule": args.rule,
            "best": str(best),
            **(
                {
                    "jerk_reference_M_J": reference_jerk,
                    "max_jerk_fraction": args.max_jerk_fraction,
                    "min_path_mm": args.min_path_mm,
                    "min_late_path_mm": args.min_late_path_mm,
                }
                if smooth
                else {}
            ),
            "ranking": [
                {
                    "checkpoint": str(path),
                    "sha256": sha256_file(path),
                    "frames": trained[path],
                    "kappa_m": scenes[path].motion_penalty_scale,
                    **{c: float(v) for c, v in zip(COLUMNS, rows[path], strict=True)},
                    **({"excluded": reasons[path]} if smooth else {}),
                }
                for path in ranking
            ],
        }
        print(f"wrote {write_json(args.json, payload)}")
    if args.plot:
        png = plot_ranking(args.algorithm, args.seeds, rows, trained, best, args.plot, key)
        print(f"wrote {png}")
    return 0


def _rows_on_ray(args: argparse.Namespace, paths: list[Path], scenes: dict):
    """``--ray``: every (candidate, seed) episode, and the smooth rule's c3 reference ones,
    as Ray tasks; the candidates' mean rows and the reference's M_J (None for r_e), the
    same numbers as the sequential loop."""
    from multicam_bringup.commands.ray_tasks import rows_on_ray

    seeds = list(enumerate(args.seeds))
    episodes = [
        ((path, i), args.algorithm, path, seed, args.frames, scenes[path])
        for path in paths
        for i, seed in seeds
    ]
    if args.rule in ("smooth", "settle"):
        episodes += [
            (("reference", i), "c3", args.jerk_reference, seed, args.frames, None)
            for i, seed in seeds
        ]
    logs = Path(args.json).parent / "select_logs" if args.json else None
    got = rows_on_ray(args.ray, episodes, logs)
    rows = {path: np.mean([got[(path, i)] for i, _ in seeds], axis=0) for path in paths}
    if args.rule not in ("smooth", "settle"):
        return rows, None
    reference = np.mean([got[("reference", i)] for i, _ in seeds], axis=0)
    return rows, float(reference[COLUMNS.index("M_J")])


def plot_ranking(algorithm, seeds, rows, trained, best, png, key="r_e") -> Path:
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
            [trained[best] / 1e3],
            [rows[best][index]],
            "o",
            markersize=11,
            markerfacecolor="none",
            markeredgecolor="tab:red",
            label=f"best {key}: {best.name}",
        )
        axis.set_xlabel("training frames (thousands)")
        axis.set_title(f"{column} per frame, seeds {', '.join(map(str, seeds))}", fontsize=9)
    axes[0].legend(fontsize=7)
    figure.suptitle(f"multicam select {algorithm}: candidates ranked by {key}")
    figure.tight_layout()
    path = Path(png)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path
