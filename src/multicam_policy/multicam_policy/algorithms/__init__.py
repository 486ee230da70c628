"""Camera-movement algorithms: ``make_policy(algorithm, seed, checkpoint, config)``."""

from multicam_policy.algorithms.registry import UnknownAlgorithmError, make_policy

__all__ = ["UnknownAlgorithmError", "make_policy"]
