"""The extrinsic reward each policy earns, term by term (an analysis, not a timing).

Runs static, random (a new uniform action every frame), "random held 4" (a uniform action
held for 4 frames: what an untrained learned policy with frame skip 4 does) and any
checkpoints given, on sequences that are not the test sequence, and prints the mean per
frame of each r_e term (coverage, staleness, tool, jerk penalty — the penalty only counts
for jerk) and of M_V and M_R. It answers "does the learner earn more reward than the
baselines?" without looking at seed 1000 (docs/training.md). To rank checkpoints (training
snapshots) against each other, ``multicam select`` does the same off all Table I seeds.

    .venv/bin/python benchmarks/reward_by_policy.py --checkpoint c3=runs/train/c3.pt
"""

from __future__ import annotations

import argparse

import numpy as np

from multicam_bringup.studies.selection import COLUMNS, mean_terms
from multicam_policy.algorithms import make_policy


class HeldRandom:
    """Uniform random actions, each held for ``hold`` frames (seeded like ``random``)."""

    algorithm = "random"
    observation_kind = None

    def __init__(self, seed: int, hold: int = 4) -> None:
        self.seed = seed
        self.hold = hold

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.frame = 0
        self.action = np.zeros(6, dtype=int)

    def act(self, observation) -> np.ndarray:
        if self.frame % self.hold == 0:
            self.action = self.rng.integers(-1, 2, 6)
        self.frame += 1
        return self.action


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[2000, 2001, 2002, 900, 901])
    parser.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="ALGO=PATH",
        help="a learned policy to add (repeatable), e.g. c3=runs/train/c3.pt",
    )
    args = parser.parse_args()
    if 1000 in args.seeds:
        parser.error("seed 1000 is the test sequence; this analysis stays off it")
    policies = {
        "static": lambda seed: make_policy("static", seed),
        "random": lambda seed: make_policy("random", seed),
        "random held 4": HeldRandom,
    }
    for spec in args.checkpoint:
        algorithm, _, path = spec.partition("=")
        if not path:
            parser.error(f"--checkpoint wants ALGO=PATH, got {spec!r}")
        policies[f"{algorithm} ({path})"] = lambda seed, a=algorithm, p=path: make_policy(
            a, seed, checkpoint=p
        )
    print(f"seeds {args.seeds}, 1000 frames, means per frame")
    header = "  ".join(f"{name[:12]:>12}" for name in COLUMNS)
    print(f"{'policy':<40}  {header}")
    for name, make in policies.items():
        values = "  ".join(f"{value:12.4f}" for value in mean_terms(make, args.seeds))
        print(f"{name:<40}  {values}")


if __name__ == "__main__":
    main()
