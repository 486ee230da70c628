"""Select's core: candidates ranked by what they earn off the Table I seeds (``multicam
select``, and ``train-sweep`` for each grid point's snapshots).

Each candidate checkpoint runs in-process on selection sequences, one
:func:`episode_row` task per (candidate, seed) on the executor given, and the candidates
are ranked by a :class:`Rule` (docs/training.md): ``r_e``, the reward per frame training
maximises; ``smooth``, the highest M_R within the M_J and path limits; ``settle``, the
highest M_V + 1.5 M_R among candidates whose cameras settle. :func:`select` makes the
:class:`Selection`, :func:`report_selection` prints it and writes its files.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from multicam_bringup.studies.executor import (
    CPUS_PER_EPISODE,
    Executor,
    StudyFailedError,
    Task,
    finished,
)
from multicam_common.files import sha256_file, write_json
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
    """:data:`COLUMNS` of one episode of ``checkpoint`` on ``seed`` (the task of
    :func:`select`: everything it needs is in its arguments)."""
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


@dataclass(frozen=True)
class Rule:
    """How the candidates are ranked: ``name`` one of :data:`RULES`, and the limits of
    smooth and settle (``jerk_reference``: the c3 checkpoint whose M_J on the same seeds
    sets the jerk limit, None = the shipped c3)."""

    name: str = "r_e"
    jerk_reference: str | None = None
    max_jerk_fraction: float = MAX_JERK_FRACTION
    min_path_mm: float = MIN_PATH_MM
    min_late_path_mm: float = MIN_LATE_PATH_MM

    @property
    def smooth(self) -> bool:
        """Ranked by penalty-free metrics within a c3 reference's M_J (smooth, settle)."""
        return self.name in ("smooth", "settle")

    @classmethod
    def from_args(cls, args: argparse.Namespace, name: str) -> Rule:
        """The rule ``name`` with the limits of :func:`add_rule_arguments`."""
        return cls(
            name,
            args.jerk_reference,
            args.max_jerk_fraction,
            args.min_path_mm,
            args.min_late_path_mm,
        )


def check_selection(seeds: Sequence[int], rule: Rule) -> None:
    """Refuse the Table I seeds and limits out of range, before any episode runs.

    Raises:
        ValueError: a seed of Table I, or a limit out of range (the message names it).
    """
    table = sorted(set(seeds) & set(TABLE_SEEDS))
    if table:
        raise ValueError(
            f"seeds {table} are Table I sequences (1000-1010); selecting on them would "
            "tune the policy to its evaluation"
        )
    if not 0 < rule.max_jerk_fraction or min(rule.min_path_mm, rule.min_late_path_mm) < 0:
        raise ValueError(
            "--max-jerk-fraction must be > 0, --min-path-mm and --min-late-path-mm >= 0"
        )


@dataclass(frozen=True)
class Selection:
    """The candidates of one selection, ranked.

    Attributes:
        rows: per candidate, the mean over the seeds of its :data:`COLUMNS`.
        reference_jerk: the c3 reference's M_J (None for the r_e rule).
        ranking: the candidates, best first (the eligible ones ahead).
        reasons: per candidate, why it is not eligible ("" when it is).
        trained: per candidate, the frames it was trained for.
        scenes: per candidate, the scene config it was trained on.
    """

    algorithm: str
    seeds: list[int]
    frames: int | None
    rule: Rule
    rows: dict
    reference_jerk: float | None
    ranking: list[Path]
    reasons: dict
    trained: dict
    scenes: dict

    @property
    def best(self) -> Path:
        return self.ranking[0]

    @property
    def key(self) -> str:
        """The column the winner is named by."""
        return "M_R" if self.rule.smooth else "r_e"


def select(
    executor: Executor,
    algorithm: str,
    paths: Sequence[Path],
    seeds: Sequence[int],
    frames: int | None,
    rule: Rule,
    log_dir: Path | None = None,
) -> Selection:
    """Run every (candidate, seed) episode, and the smooth rules' c3 reference ones, as
    tasks of ``executor``; the candidates ranked by ``rule``.

    Args:
        paths: the candidate checkpoints (:func:`candidates`).
        log_dir: where each task's log goes on Ray (default: a folder in the temp dir).

    Raises:
        CheckpointError: a candidate is not a checkpoint of ``algorithm``.
        ValueError: the candidates were trained on different scene configs.
        StudyFailedError: episodes failed (each was printed with its reason).
    """
    seeds = list(seeds)
    ignore = ("motion_penalty_scale",) if rule.smooth else ()
    scenes, trained = common_scene(algorithm, paths, ignore)
    episodes = [
        ((path, i), algorithm, path, seed, scenes[path])
        for path in paths
        for i, seed in enumerate(seeds)
    ]
    if rule.smooth:
        episodes += [
            (("reference", i), "c3", rule.jerk_reference, seed, None)
            for i, seed in enumerate(seeds)
        ]
    logs = log_dir or Path(tempfile.gettempdir()) / f"multicam-select-{os.getpid()}"
    tasks, keys = [], {}
    for index, (key, name, checkpoint, seed, config) in enumerate(episodes):
        task_name = f"{index:04d}-{Path(str(checkpoint)).stem}-seed{seed}"
        arguments = (name, checkpoint, seed, frames, config)
        tasks.append(
            Task(task_name, episode_row, arguments, CPUS_PER_EPISODE, logs / f"{task_name}.log")
        )
        keys[task_name] = key
    failed: dict[str, str] = {}
    got = {
        keys[outcome.task.name]: outcome.value
        for outcome in finished(executor.map(tasks, f"select {algorithm}"), failed)
    }
    if failed:
        raise StudyFailedError(failed, len(tasks), "episodes", resumes=False)
    rows = {path: np.mean([got[(path, i)] for i in range(len(seeds))], axis=0) for path in paths}
    reference_jerk, reasons = None, dict.fromkeys(paths, "")
    if rule.smooth:
        reference = np.mean([got[("reference", i)] for i in range(len(seeds))], axis=0)
        reference_jerk = float(reference[COLUMNS.index("M_J")])
    if rule.name == "settle":
        ranking, reasons = settle_ranking(rows, reference_jerk, rule.max_jerk_fraction)
    elif rule.smooth:
        ranking, reasons = smooth_ranking(
            rows, reference_jerk, rule.max_jerk_fraction, rule.min_path_mm, rule.min_late_path_mm
        )
    else:
        ranking = sorted(paths, key=lambda p: -rows[p][R_E])
    return Selection(
        algorithm, seeds, frames, rule, rows, reference_jerk, ranking, reasons, trained, scenes
    )


def report_selection(
    selection: Selection,
    copy_best: str | Path | None = None,
    json_path: str | Path | None = None,
    plot: str | Path | None = None,
) -> bool:
    """Print the ranking; when its best is eligible, copy it to ``copy_best`` and write
    the ranking to ``json_path`` and its plot to ``plot`` (each when given).

    Returns:
        Whether the best candidate is within the limits (else nothing is copied or
        written, and stderr says why).
    """
    rule, rows, reasons = selection.rule, selection.rows, selection.reasons
    order = {
        "settle": "best M_V + 1.5 M_R within the limits first",
        "smooth": "best M_R within the limits first",
    }.get(rule.name, "best r_e first")
    paths = selection.ranking
    width = max(len(str(p)) for p in paths)
    print(f"{selection.algorithm}: seeds {selection.seeds}, means per frame (path: mm), {order}")
    if rule.smooth:
        fraction, reference = rule.max_jerk_fraction, selection.reference_jerk
        jerk = f"limits: M_J <= {fraction:g} x c3's {reference:.1f} = {fraction * reference:.1f}; "
        if rule.name == "settle":
            print(
                jerk + f"every camera <= {MAX_REVERSALS_PER_S:g} reversals/s, path efficiency >= "
                f"{MIN_PATH_EFFICIENCY:g}"
            )
        else:
            print(
                jerk + f"every camera's path >= {rule.min_path_mm:g} mm, after frame 200 >= "
                f"{rule.min_late_path_mm:g} mm"
            )
    print(f"{'checkpoint':<{width}}  " + "  ".join(f"{c[:12]:>12}" for c in COLUMNS))
    for path in paths:
        line = f"{str(path):<{width}}  " + "  ".join(f"{v:12.4f}" for v in rows[path])
        print(line + (f"  out: {reasons[path]}" if reasons[path] else ""))
    best, key = selection.best, selection.key
    if reasons[best]:
        print(
            f"multicam select: no candidate is within the limits ({reasons[best]})", file=sys.stderr
        )
        return False
    print(f"best: {best} ({key} {rows[best][COLUMNS.index(key)]:.4f})")
    if copy_best:
        target = Path(copy_best)
        if not (target.exists() and target.resolve() == best.resolve()):
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(best, target)
            print(f"copied {best} -> {target}")
    if json_path:
        print(f"wrote {write_json(json_path, selection_document(selection))}")
    if plot:
        png = plot_ranking(
            selection.algorithm, selection.seeds, rows, selection.trained, best, plot, key
        )
        print(f"wrote {png}")
    return True


def selection_document(selection: Selection) -> dict:
    """The ranking as select's ``--json`` writes it."""
    rule, rows = selection.rule, selection.rows
    return {
        "algorithm": selection.algorithm,
        "seeds": list(selection.seeds),
        "frames": selection.frames,
        "rule": rule.name,
        "best": str(selection.best),
        **(
            {
                "jerk_reference_M_J": selection.reference_jerk,
                "max_jerk_fraction": rule.max_jerk_fraction,
                "min_path_mm": rule.min_path_mm,
                "min_late_path_mm": rule.min_late_path_mm,
            }
            if rule.smooth
            else {}
        ),
        "ranking": [
            {
                "checkpoint": str(path),
                "sha256": sha256_file(path),
                "frames": selection.trained[path],
                "kappa_m": selection.scenes[path].motion_penalty_scale,
                **{c: float(v) for c, v in zip(COLUMNS, rows[path], strict=True)},
                **({"excluded": selection.reasons[path]} if rule.smooth else {}),
            }
            for path in selection.ranking
        ],
    }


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
