"""A3C + ICM learning machinery on tiny problems (real torch training, real worker processes)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from multicam_common.errors import ObservationError
from multicam_common.names import TEST_SEED
from multicam_policy.a3c import (
    EnvStream,
    SharedAdam,
    advantages_and_returns,
    collect_rollout,
    push_gradients,
    rollout_loss,
    training_seed,
)
from multicam_policy.algorithms.learned import LearnedPolicy
from multicam_policy.checkpoint import load_checkpoint
from multicam_policy.config import TrainingConfigError, default_config
from multicam_policy.icm import CuriosityAgent, CuriosityModule
from multicam_policy.models import AXES, CHOICES, observation_layout, observation_to_tensors
from multicam_policy.toy_env import MatchTargetEnv, make_match_target_env

from helpers.checkpoints import toy_train

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

# Small, fast networks; the toy task is a per-frame bandit, so no discounting is needed.
TINY = {
    "hidden_units": 64,
    "icm_feature_units": 64,
    "learning_rate": 3e-3,
    "discount": 0.0,
    "log_every_frames": 1000,
    "checkpoint_every_frames": 100_000,
    "episode_frames": 200,
    "action_repeat": 1,
}


def _evaluate(policy: LearnedPolicy, frames: int = 300) -> float:
    env = MatchTargetEnv(policy.algorithm, seed=5, frames=frames)
    observation, _ = env.reset(seed=5)
    policy.reset()
    rewards = []
    for _ in range(frames):
        observation, reward, _, _, _ = env.step(policy.act(observation).astype(np.int64) + 1)
        rewards.append(reward)
    return float(np.mean(rewards))


def _toy_train(out, workers: int, frames: int, seed: int = 3, **changes):
    config = default_config("q3d").replace(**{**TINY, **changes})
    return toy_train("q3d", out, frames, workers=workers, seed=seed, config=config)


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    """One worker trains q3d's MLP on the match-the-target task for 14k frames.

    One worker, fixed seeds and a frame budget (not a time budget) make the run
    deterministic, so its score does not depend on the machine or its load.
    """
    return _toy_train(tmp_path_factory.mktemp("toy"), workers=1, frames=14_000)


@pytest.fixture(scope="module")
def two_worker_run(tmp_path_factory):
    """Two asynchronous workers on the same problem: for the mechanics, not for a score."""
    return _toy_train(tmp_path_factory.mktemp("toy2"), workers=2, frames=4_000)


def test_a3c_finds_the_trivial_policy_on_a_tiny_problem(toy_run):
    # A random policy matches 1/3 of the axes; copying the displayed target matches all.
    policy = LearnedPolicy("q3d", seed=0, checkpoint=toy_run.checkpoint)
    assert _evaluate(policy) > 0.7
    assert toy_run.rows[-1]["r_e"] > toy_run.rows[0]["r_e"] + 0.25


def test_a_one_worker_run_is_the_same_on_every_run_with_the_same_seed(tmp_path):
    first = _toy_train(tmp_path / "a", workers=1, frames=2_000)
    second = _toy_train(tmp_path / "b", workers=1, frames=2_000)
    # (The log rows are cut where the trainer finds the shared frame counter, which depends
    # on timing; the weights and what they do are the run's result.)
    assert first.frames == second.frames
    weights_a = load_checkpoint(first.checkpoint).model_state
    weights_b = load_checkpoint(second.checkpoint).model_state
    assert weights_a.keys() == weights_b.keys()
    assert all(torch.equal(weights_a[name], weights_b[name]) for name in weights_a)
    policy_a = LearnedPolicy("q3d", seed=0, checkpoint=first.checkpoint)
    policy_b = LearnedPolicy("q3d", seed=0, checkpoint=second.checkpoint)
    assert _evaluate(policy_a, frames=100) == _evaluate(policy_b, frames=100)


def test_icm_inverse_loss_falls_while_training(toy_run):
    first, last = toy_run.rows[0]["inverse_loss"], toy_run.rows[-1]["inverse_loss"]
    assert last < 0.3 * first


def test_every_worker_pushes_gradients_to_the_shared_model(two_worker_run):
    run = two_worker_run
    assert len(run.updates_per_worker) == 2
    assert all(count > 0 for count in run.updates_per_worker)
    assert all(norm > 0 for norm in run.gradient_norm_per_worker)
    # The shared Adam's step counter lives in shared memory: it counts every worker's update.
    optimizer_state = load_checkpoint(run.checkpoint).optimizer_state
    assert int(optimizer_state["state"][0]["step"]) == sum(run.updates_per_worker)
    # The frame counter adds up every worker's frames: it reaches the target, overshooting
    # by at most one rollout per worker.
    rollout = TINY["action_repeat"] * default_config("q3d").n_steps
    assert 4_000 <= run.frames <= 4_000 + 2 * rollout


def test_push_gradients_moves_the_shared_parameters_against_the_local_gradient():
    config = default_config("q3d").replace(
        hidden_units=16, icm_feature_units=16, learning_rate=0.01
    )
    layout = observation_layout("q3d")
    shared = CuriosityAgent(layout, config)
    shared.share_memory()
    optimizer = SharedAdam(shared.parameters(), lr=config.learning_rate)
    local = CuriosityAgent(layout, config)
    local.load_state_dict(shared.state_dict())
    before = shared.policy.value_head.bias.detach().clone()
    local.policy.value_head.bias.sum().backward()  # gradient +1 on the value bias
    push_gradients(local, shared, optimizer, grad_clip=40.0)
    after = shared.policy.value_head.bias.detach()
    assert torch.allclose(after, before - 0.01, atol=1e-6)  # Adam's first step is lr * sign
    assert local.policy.value_head.bias.detach().equal(before)  # the local copy is untouched


def _transition(generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    state = torch.rand(1, 90, generator=generator) * 0.1
    next_state = torch.rand(1, 90, generator=generator) * 0.1
    action = torch.randint(0, CHOICES, (1, AXES), generator=generator)
    return state, next_state, action


def test_intrinsic_reward_is_larger_for_surprising_transitions():
    torch.manual_seed(0)
    config = default_config("q3d").replace(icm_feature_units=32)
    icm = CuriosityModule(observation_layout("q3d"), config)
    optimizer = torch.optim.Adam(icm.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(1)
    state, next_state, action = _transition(generator)
    for _ in range(200):  # the same transition, over and over: it stops being surprising
        terms = icm(state, next_state, action)
        optimizer.zero_grad()
        (
            (1 - config.icm_forward_weight) * terms.inverse_loss
            + config.icm_forward_weight * terms.forward_loss
        ).backward()
        optimizer.step()
    with torch.no_grad():
        repeated = float(icm(state, next_state, action).intrinsic_reward)
        surprising = [float(icm(*_transition(generator)).intrinsic_reward) for _ in range(20)]
    assert repeated < 0.2 * np.median(surprising)


def test_intrinsic_reward_is_eta_half_the_squared_feature_error():
    config = default_config("c3").replace(icm_eta=0.5)
    icm = CuriosityModule(observation_layout("c3"), config)
    images = torch.randint(0, 256, (2, 3, 120, 160), dtype=torch.uint8)
    action = torch.zeros(1, AXES, dtype=torch.long)
    terms = icm(images[:1], images[1:], action)
    with torch.no_grad():
        phi = icm.encoder(images[:1])
        one_hot = torch.nn.functional.one_hot(action, CHOICES).float().view(1, -1)
        predicted = icm.forward_model(torch.cat([phi, one_hot], dim=1))
        expected = 0.5 / 2 * (predicted - icm.encoder(images[1:])).pow(2).sum()
    assert float(terms.intrinsic_reward) == pytest.approx(float(expected), rel=1e-5)


def test_gae_with_lambda_one_is_the_bootstrapped_discounted_return():
    rewards = torch.tensor([1.0, 0.0, 2.0, 1.0])
    values = torch.tensor([0.5, 0.2, 0.1, 0.3])
    ended = torch.tensor([False, True, False, False])
    next_values = torch.tensor([0.0, 0.0, 0.0, 4.0])  # episode ended at 1 (terminal), bootstrap 4
    advantages, returns = advantages_and_returns(rewards, values, next_values, ended, 0.9, 1.0)
    expected = torch.tensor([1.0 + 0.9 * 0.0, 0.0, 2.0 + 0.9 * (1.0 + 0.9 * 4.0), 1.0 + 0.9 * 4.0])
    assert torch.allclose(returns, expected)
    assert torch.allclose(advantages, expected - values)


def test_training_seeds_are_distinct_and_never_the_test_sequence():
    seeds = {
        training_seed(run, worker, episode)
        for run in range(3)
        for worker in range(4)
        for episode in range(500)
    }
    assert len(seeds) == 3 * 4 * 500
    assert TEST_SEED not in seeds


@pytest.mark.parametrize("algorithm", ["q3d", "c1", "c2", "c3", "jerk"])
def test_every_learned_algorithm_gets_6_by_3_logits_from_its_observation(algorithm):
    env = MatchTargetEnv(algorithm, seed=0)
    observation, _ = env.reset(seed=0)
    layout = observation_layout(algorithm)
    agent = CuriosityAgent(layout, default_config(algorithm))
    main, motion = observation_to_tensors(observation, layout)
    logits, value, _ = agent.policy(main, motion)
    assert logits.shape == (1, AXES, CHOICES) and value.shape == (1,)
    assert main.shape[1] == {"q3d": 90, "c1": 1, "c2": 2, "c3": 3, "jerk": 3}[algorithm]
    assert (motion is not None) == (algorithm == "jerk")


def test_a_wrong_observation_is_a_named_error():
    with pytest.raises(ObservationError, match="c3 expects an image of shape"):
        observation_to_tensors(np.zeros((60, 80, 3), np.uint8), observation_layout("c3"))
    with pytest.raises(ObservationError, match="dict with image and motion"):
        observation_to_tensors(np.zeros((120, 160, 3), np.uint8), observation_layout("jerk"))


def test_a_bad_hyperparameter_is_a_named_error():
    with pytest.raises(TrainingConfigError, match="discount"):
        default_config("c3").replace(discount=1.5)
    with pytest.raises(TrainingConfigError, match="unknown"):
        default_config("c3").replace(learnig_rate=1e-3)
    with pytest.raises(TrainingConfigError, match="algorithm"):
        default_config("static")


def test_lstm_variant_trains_on_the_tiny_problem(tmp_path):
    config = default_config("q3d").replace(**TINY, use_lstm=True)
    result = toy_train("q3d", tmp_path, 2000, config=config)
    policy = LearnedPolicy("q3d", seed=0, checkpoint=result.checkpoint)
    assert policy.model.lstm is not None
    assert result.frames >= 2000 and np.isfinite(result.rows[-1]["value_loss"])


def test_action_repeat_holds_each_decision_for_k_environment_frames():
    layout = observation_layout("q3d")
    agent = CuriosityAgent(
        layout, default_config("q3d").replace(hidden_units=16, icm_feature_units=16)
    )
    stream = EnvStream("q3d", make_match_target_env, None, 50, 0, 0)
    generator = torch.Generator().manual_seed(0)
    rollout, _ = collect_rollout(agent, stream, layout, 5, None, generator, action_repeat=4)
    assert rollout.actions.shape == (5, AXES) and rollout.frames == 20
    assert stream.env._frame == 20
    assert 0.0 <= float(rollout.extrinsic.max()) <= 4.0  # r_e summed over the 4 frames
    # An episode end cuts the last hold short: 50 frames = 12 holds of 4 + one of 2.
    rollout, _ = collect_rollout(agent, stream, layout, 8, None, generator, action_repeat=4)
    assert rollout.frames == 30 and bool(rollout.ended[-1])


def test_the_entropy_bonus_anneals_linearly_and_reaches_the_policy_loss():
    default = default_config("c3")  # 0.02 -> 0 over 400 k frames (docs/training.md)
    assert default.entropy_coef_at(200_000) == pytest.approx(0.01)
    assert default.entropy_coef_at(10**9) == 0.0
    constant = default.replace(entropy_anneal_frames=0)
    assert constant.entropy_coef_at(10**9) == constant.entropy_coef
    annealed = constant.replace(entropy_anneal_frames=1000, entropy_coef_final=0.002)
    assert annealed.entropy_coef_at(0) == pytest.approx(0.02)
    assert annealed.entropy_coef_at(500) == pytest.approx(0.011)
    assert annealed.entropy_coef_at(5000) == pytest.approx(0.002)
    with pytest.raises(TrainingConfigError, match="entropy_coef_final"):
        constant.replace(entropy_coef_final=-0.1)

    layout = observation_layout("q3d")
    config = default_config("q3d").replace(hidden_units=16, icm_feature_units=16)
    agent = CuriosityAgent(layout, config)
    stream = EnvStream("q3d", make_match_target_env, None, 50, 0, 0)
    rollout, _ = collect_rollout(agent, stream, layout, 5, None, torch.Generator(), 1)
    _, without = rollout_loss(agent, rollout, config, entropy_coef=0.0)
    _, with_bonus = rollout_loss(agent, rollout, config, entropy_coef=0.5)
    # The bonus is summed over the rollout's decisions: 5 * mean entropy * 0.5.
    assert without.policy_loss - with_bonus.policy_loss == pytest.approx(
        0.5 * 5 * without.entropy, rel=1e-4
    )


def test_the_initial_hold_logit_makes_hold_the_likely_first_choice_of_every_axis():
    layout = observation_layout("q3d")
    main = torch.randn(64, 90) * 0.05  # keypoints in metres
    config = default_config("q3d").replace(hidden_units=16, initial_hold_logit=2.0)
    agent = CuriosityAgent(layout, config)
    logits, _, _ = agent.policy(main)
    hold = torch.softmax(logits, dim=-1)[..., 1]  # category 1 = a move of 0 mm
    expected = np.exp(2.0) / (np.exp(2.0) + 2.0)  # 0.787
    assert float(hold.min()) > expected - 0.05 and float(hold.max()) < expected + 0.05
    uniform = CuriosityAgent(layout, default_config("q3d").replace(hidden_units=16))
    logits, _, _ = uniform.policy(main)
    assert abs(float(torch.softmax(logits, dim=-1)[..., 1].mean()) - 1 / 3) < 0.05


def _jerk_agent(repeat_move_logit: float) -> CuriosityAgent:
    config = default_config("jerk").replace(
        hidden_units=16, conv_channels=4, repeat_move_logit=repeat_move_logit
    )
    torch.manual_seed(0)
    return CuriosityAgent(observation_layout("jerk"), config)


def test_the_repeat_move_prior_puts_its_bonus_on_each_axis_last_applied_move():
    layout = observation_layout("jerk")
    last = np.array([1, 0, -1, 1, 0, -1], np.float32)
    motion = np.zeros((6, 6), np.float32)
    motion[-1] = last
    motion[-2] = -last  # only the newest move counts
    # Wall coordinates of +-1 (inputs after the moves, mm / 50) are not taken for a move.
    position = np.tile(np.array([50.0, -50.0], np.float32), (3, 1))
    image = np.zeros((120, 160, 3), np.uint8)
    observation = {"image": image, "motion": motion, "position": position}
    main, moves = observation_to_tensors(observation, layout)
    assert moves.shape == (1, 42)
    with torch.no_grad():
        plain = _jerk_agent(0.0).policy(main, moves)[0]
        prior = _jerk_agent(3.0).policy(main, moves)[0]
    bonus = (prior - plain)[0]
    expected = torch.zeros(AXES, CHOICES)
    expected[torch.arange(AXES), torch.from_numpy(last).long() + 1] = 3.0
    assert torch.allclose(bonus, expected, atol=1e-6)
    # A clamped, fractional move (0.4 mm) counts as its nearest category: hold.
    motion[-1, 0] = 0.4
    main, moves = observation_to_tensors(observation, layout)
    with torch.no_grad():
        clamped = _jerk_agent(3.0).policy(main, moves)[0] - plain
    assert int(clamped[0, 0].argmax()) == 1


def _change_rate(repeat_move_logit: float, decisions: int = 400) -> float:
    """Fraction of decisions on which an untrained jerk policy changes an axis's move."""
    layout = observation_layout("jerk")
    agent = _jerk_agent(repeat_move_logit)
    stream = EnvStream("jerk", make_match_target_env, None, decisions + 1, 0, 0)
    rollout, _ = collect_rollout(
        agent, stream, layout, decisions, None, torch.Generator().manual_seed(1)
    )
    moves = rollout.actions.numpy()
    return float(np.mean(moves[1:] != moves[:-1]))


def test_with_the_repeat_move_prior_an_untrained_policy_explores_with_persistent_moves():
    # Uniform per-axis sampling changes an axis's move on 2/3 of the decisions; a bonus b
    # on the last move changes it with probability 2 / (e^b + 2): 0.09 for b = 3.
    assert _change_rate(0.0) == pytest.approx(2 / 3, abs=0.04)
    assert _change_rate(3.0) == pytest.approx(2 / (np.exp(3.0) + 2), abs=0.03)


def test_the_repeat_move_prior_needs_the_motion_input():
    config = default_config("c3").replace(repeat_move_logit=2.0)
    with pytest.raises(TrainingConfigError, match="repeat_move_logit.*motion input"):
        CuriosityAgent(observation_layout("c3"), config)
    with pytest.raises(TrainingConfigError, match="repeat_move_logit"):
        default_config("jerk").replace(repeat_move_logit=-1.0)


def test_the_penalty_curriculum_ramps_the_jerk_penalty_into_the_return():
    config = default_config("jerk").replace(motion_penalty_ramp_frames=1000)
    assert [config.motion_penalty_weight_at(f) for f in (0, 250, 1000, 10**6)] == [
        0.0,
        0.25,
        1.0,
        1.0,
    ]
    assert default_config("jerk").motion_penalty_weight_at(0) == 1.0  # off: full penalty
    from multicam_policy.train import make_multicam_env

    # Two streams on one sequence with the same zig-zag moves: the return of the one at
    # weight 0.25 gets back 3/4 of the penalty; both episodes keep the full-penalty r_e.
    zigzag = [np.full(6, 2), np.full(6, 0), np.full(6, 1)]
    streams = [EnvStream("jerk", make_multicam_env, None, 20, 0, 0) for _ in range(2)]
    reference = make_multicam_env("jerk", training_seed(0, 0, 0), None, 20)
    reference.reset(seed=training_seed(0, 0, 0))
    gained, penalties = [], []
    for step in range(6):
        action = zigzag[step % 3]
        rewards = []
        for stream, weight in zip(streams, (1.0, 0.25), strict=True):
            stream.current()
            rewards.append(stream.step(action, repeat=2, penalty_weight=weight)[1])
        gained.append(rewards[1] - rewards[0])
        penalties.append(sum(reference.step(action)[4]["jerk_penalty"] for _ in range(2)))
    assert sum(penalties) > 0
    assert gained == pytest.approx([0.75 * p for p in penalties], rel=1e-9, abs=1e-12)
    assert streams[0].extrinsic == streams[1].extrinsic
    # c3's env reports the penalty but does not subtract it: nothing is given back.
    c3 = EnvStream("c3", make_multicam_env, None, 12, 0, 0)
    c3.current()
    plain = EnvStream("c3", make_multicam_env, None, 12, 0, 0)
    plain.current()
    assert c3.step(zigzag[0], 2, penalty_weight=0.0)[1] == plain.step(zigzag[0], 2)[1]
