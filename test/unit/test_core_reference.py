"""The scene core gives, frame by frame and to the last bit, what it gave before it was made
faster (issue 13): M_V, M_R, reward terms, observations, info, visibility and state.

The reference values come from the old core (see test/core_reference.py for the command).
"""

from __future__ import annotations

import numpy as np
import pytest
from core_reference import CASES, REFERENCE_PATH, record


@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE_PATH) as data:
        return {key: data[key] for key in data.files}


@pytest.mark.parametrize("case", CASES, ids=[case[0] for case in CASES])
def test_every_frame_equals_the_old_core(case, reference):
    name, algorithm, seed, frames, overrides = case
    fresh = record(algorithm, seed, frames, overrides)
    for key in ("M_V", "M_R", "reward", "terms"):
        old = reference[f"{name}/{key}"]
        assert fresh[key].shape == old.shape
        differs = np.flatnonzero(np.any((fresh[key] != old).reshape(frames, -1), axis=1))
        assert differs.size == 0, f"{name} {key}: first differing frame {differs[:1]}"
    differs = np.flatnonzero(fresh["digest"] != reference[f"{name}/digest"])
    assert differs.size == 0, f"{name}: observation/info/state differ from frame {differs[:1]}"


def test_the_reference_is_sensitive_to_one_changed_pixel(reference):
    """The digest does see a single flipped visibility bit (the comparison can fail)."""
    import core_reference

    original = core_reference._digest
    calls = {"n": 0}

    def tampered(observation, info, frame):
        calls["n"] += 1
        if calls["n"] == 40:
            frame.visible[1, 60, 80] ^= True
        return original(observation, info, frame)

    core_reference._digest = tampered
    try:
        fresh = record("c1", 11, 50, {})
    finally:
        core_reference._digest = original
    old = reference["c1_11/digest"][:50]
    assert np.flatnonzero(fresh["digest"] != old).tolist() == [39]
