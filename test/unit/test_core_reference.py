"""The scene core gives, frame by frame, what it gave before it was made faster (issue 13):
M_V, M_R, reward terms, observations, info, visibility and state to the last bit on any
machine, the tissue points within rounding, and all of it to the last bit on a machine of
the kind that wrote the reference (see test/helpers/core_reference.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from helpers.core_reference import CASES, FLOAT_SUMMARY, REFERENCE_PATH, machine_kind, record

FLOAT_RTOL = 1e-9  # the float sums of two machines differ in the last bits only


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
    differs = np.flatnonzero(fresh["exact"] != reference[f"{name}/exact"])
    assert differs.size == 0, f"{name}: observation/info/state differ from frame {differs[:1]}"
    old_floats = reference[f"{name}/floats"]
    assert fresh["floats"].shape == old_floats.shape == (frames, FLOAT_SUMMARY)
    close = np.isclose(fresh["floats"], old_floats, rtol=FLOAT_RTOL, atol=0.0).all(axis=1)
    differs = np.flatnonzero(~close)
    assert differs.size == 0, f"{name}: tissue points / float observation from frame {differs[:1]}"


@pytest.mark.parametrize("case", CASES, ids=[case[0] for case in CASES])
def test_on_the_reference_machines_kind_every_bit_is_the_same(case, reference):
    """Floats included (numpy's and numba's float bits depend on the CPU's SIMD kind)."""
    name, algorithm, seed, frames, overrides = case
    key = f"{name}/digest@{machine_kind()}"
    if key not in reference:
        pytest.skip(f"no full-bit reference for a {machine_kind()} machine (the checks above ran)")
    fresh = record(algorithm, seed, frames, overrides)
    differs = np.flatnonzero(fresh["digest"] != reference[key])
    assert differs.size == 0, f"{name}: some bit differs from frame {differs[:1]}"


def test_the_reference_is_sensitive_to_one_changed_pixel(reference):
    """The exact digest does see a single flipped visibility bit (the comparison can fail)."""
    from helpers import core_reference

    original = core_reference._exact_digest
    calls = {"n": 0}

    def tampered(observation, info, frame):
        calls["n"] += 1
        if calls["n"] == 40:
            frame.visible[1, 60, 80] ^= True
        return original(observation, info, frame)

    core_reference._exact_digest = tampered
    try:
        fresh = record("c1", 11, 50, {})
    finally:
        core_reference._exact_digest = original
    old = reference["c1_11/exact"][:50]
    assert np.flatnonzero(fresh["exact"] != old).tolist() == [39]
