"""Camera-movement algorithms: ``make_policy(algorithm, seed, checkpoint, config)``."""

from multicam_policy.algorithms.registry import ALGORITHMS, UnknownAlgorithmError, make_policy

__all__ = ["ALGORITHMS", "UnknownAlgorithmError", "make_policy"]
