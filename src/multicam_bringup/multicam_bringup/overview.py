"""A graph run beside other algorithms on the same sequence: one table and one picture.

``multicam run --beside static planner`` (and ``make run``) runs the graph as usual, then
the ``--beside`` algorithms in-process on the same seed, frames and scene (a lockstep
graph run and the in-process episode are equal to the last digit, so this costs about a
second each instead of a graph run each), prints one line per run and writes
``OUT/overview.png`` (:func:`multicam_metrics.reports.figures.overview`).
"""

from __future__ import annotations

from pathlib import Path


def overview(
    graph_bag: Path,
    label: str,
    beside: list[str],
    seed: int,
    frames: int,
    config_file: str,
    out_png: Path,
) -> str:
    """The table of the graph run (``label``, read from ``graph_bag``) and the ``beside``
    algorithms' in-process episodes; writes ``out_png``."""
    from multicam_metrics.bags import read_run
    from multicam_metrics.reports.figures import overview as draw
    from multicam_metrics.reports.table import evaluate_records
    from multicam_policy.algorithms import make_policy
    from multicam_sim.config import scene_config_file
    from multicam_sim.episode import run_episode

    config = scene_config_file(config_file)
    records = [read_run(graph_bag)]
    for algorithm in beside:
        policy = make_policy(algorithm, seed, config=config)
        records.append(run_episode(policy, seed, frames, config=config))
    sources = [f"{label} (graph)", *(f"{algorithm} (in-process)" for algorithm in beside)]
    evaluation = evaluate_records(records, sources=sources)
    draw(evaluation, out_png)
    return table(evaluation)


def table(evaluation) -> str:
    """One line per run: M_V, M_R, M_J, and per camera the path, reversals/s and path
    efficiency."""

    def per_camera(motion: dict, name: str, digits: int) -> str:
        values = [motion[name][f"camera{i}"] for i in (1, 2, 3)]
        return "/".join("-" if v is None else f"{v:.{digits}f}" for v in values)

    lines = [
        "| run | M_V | M_R | M_J all | path mm (cameras 1/2/3) | reversals/s | path eff. |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in evaluation.runs:
        visual, motion = run.summary["visual"], run.summary["motion"]
        lines.append(
            f"| {run.source} | {visual['M_V']:.3f} | {visual['M_R']:.3f} | "
            f"{motion['M_J']['all']:.1f} | {per_camera(motion, 'path_mm', 0)} | "
            f"{per_camera(motion, 'reversals_per_s', 2)} | "
            f"{per_camera(motion, 'path_efficiency', 2)} |"
        )
    return "\n".join(lines)
