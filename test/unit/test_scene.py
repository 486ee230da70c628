"""The seeded scene: determinism, tissue motion, tool palpation, and the sequence's shape."""

from __future__ import annotations

import numpy as np

from multicam_sim.config import SceneConfig
from multicam_sim.scene import Scene
from multicam_sim.simulation import Simulation

CONFIG = SceneConfig()


def run_frames(seed: int, frames: int, actions_seed: int = 0):
    rng = np.random.default_rng(actions_seed)
    simulation = Simulation(CONFIG, seed)
    out = [simulation.reset()]
    for _ in range(frames - 1):
        out.append(simulation.step(rng.integers(-1, 2, size=6)))
    return out


def test_same_seed_gives_the_same_frames_bit_for_bit():
    first, second = run_frames(11, 40), run_frames(11, 40)
    for a, b in zip(first, second, strict=True):
        assert np.array_equal(a.state, b.state)
        assert np.array_equal(a.tissue_points_mm, b.tissue_points_mm)
        assert np.array_equal(a.camera_position_mm, b.camera_position_mm)
        assert a.reward == b.reward


def test_different_seeds_give_different_sequences():
    a, b = Scene(CONFIG, 1), Scene(CONFIG, 2)
    assert not np.allclose(a.frame(0).points_mm, b.frame(0).points_mm)
    assert not np.allclose(a.tip_x_mm, b.tip_x_mm)


def test_tissue_breathes_and_organ_bumps_stay_in_range():
    scene = Scene(CONFIG, 1000)
    heights = np.array([scene.frame(t).points_mm[..., 2] for t in range(0, 120, 4)])
    assert 0.0 < scene.organ_mm.max() <= CONFIG.organ_bump_height_mm[1] * CONFIG.organ_bumps[1]
    swing = np.ptp(heights, axis=0)
    assert swing.max() > 2.0  # 3 mm breathing at 0.25 Hz over 4 s


def test_tool_hovers_and_palpates_with_an_ascending_x_trend():
    scene = Scene(CONFIG, 1000)
    indents = np.array([scene.frame(t).indentation_mm for t in range(CONFIG.frames)])
    touching = indents > 0
    assert 0 < touching.mean() < 0.5  # palpation every few seconds, hovering otherwise
    assert indents.max() <= CONFIG.tool_indent_depth_mm[1] + 1e-9
    starts = np.flatnonzero(np.diff(touching.astype(int)) == 1)
    assert len(starts) >= 5  # 33 s with a press every 3-5 s
    first, last = scene.tip_x_mm[:100].mean(), scene.tip_x_mm[-100:].mean()
    assert last - first > 20.0


def test_tool_dimple_lowers_the_tissue_under_the_tip():
    scene = Scene(CONFIG, 1000)
    t = int(np.argmax([scene.frame(k).indentation_mm for k in range(200)]))
    frame = scene.frame(t)
    surface = scene._surface_mm(frame.time_s)
    dent = surface - frame.points_mm[..., 2]
    assert np.isclose(dent.max(), frame.indentation_mm, rtol=0.05)
    r, c = np.unravel_index(np.argmax(dent), dent.shape)
    assert abs(frame.points_mm[r, c, 0] - frame.tool_tip_mm[0]) < 1.0
    assert frame.tool_tip_mm[2] < surface[r, c]


def test_normals_point_up_and_are_unit_length():
    frame = Scene(CONFIG, 5).frame(10)
    np.testing.assert_allclose(np.linalg.norm(frame.normals, axis=-1), 1.0)
    assert np.all(frame.normals[..., 2] > 0.0)
