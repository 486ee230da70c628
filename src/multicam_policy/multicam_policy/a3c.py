"""Asynchronous advantage actor-critic (Mnih et al. 2016) with curiosity (SPEC 4).

Each worker process owns an environment stream and a local copy of the
:class:`~multicam_policy.icm.CuriosityAgent`. Per update it copies the shared weights,
takes ``n_steps`` decisions, each held for ``action_repeat`` frames (frame skip; the
transition is ``(s_t, a_t, s_{t+k})`` and its r_e the sum over the k frames), computes the
loss

    lambda * (L_policy + value_coef * L_value - entropy_coef * H) + (1-beta) L_inv + beta L_fwd

on rewards ``r_e * extrinsic_reward_scale + r_i`` with GAE(gamma, lambda) advantages,
clips the global gradient norm, hands its gradients to the shared parameters and steps
the shared Adam (whose moments live in shared memory). The A3C sums are over the rollout's
steps, the ICM terms are means (as in the ICM paper's code).

A worker's rollout, its loss and the shared-optimiser step follow in the order they run;
the loss terms are written out next to the rollout that feeds them, so the formula above
can be checked line by line.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from multicam_common.names import TEST_SEED
from multicam_policy.config import PENALISED_ALGORITHM, TrainingConfig
from multicam_policy.icm import CuriosityAgent
from multicam_policy.models import (
    ObservationLayout,
    observation_layout,
    observation_to_tensors,
    sample_actions,
)

EnvFactory = Callable[[str, int, Any, int], Any]
"""``factory(algorithm, seed, scene_config_dict_or_None, frames) -> gymnasium.Env``."""


class SharedAdam(torch.optim.Adam):
    """Adam whose moment estimates and step counts live in shared memory (A3C's shared Adam)."""

    def __init__(self, params: Any, lr: float) -> None:
        super().__init__(params, lr=lr, foreach=False)
        for group in self.param_groups:
            for parameter in group["params"]:
                state = self.state[parameter]
                state["step"] = torch.zeros(())
                state["exp_avg"] = torch.zeros_like(parameter.data)
                state["exp_avg_sq"] = torch.zeros_like(parameter.data)
                for value in state.values():
                    value.share_memory_()

    def load_shared_state(self, state_dict: dict[str, Any]) -> None:
        """Copy a saved optimizer state *into* the shared tensors (keeps them shared)."""
        saved = state_dict["state"]
        parameters = [p for group in self.param_groups for p in group["params"]]
        for index, parameter in enumerate(parameters):
            for key, value in saved.get(index, {}).items():
                self.state[parameter][key].copy_(torch.as_tensor(value))


def training_seed(run_seed: int, worker: int, episode: int) -> int:
    """The scene seed of a worker's episode: distinct per (run, worker, episode), never 1000.

    Training seeds start at 2000, so the test sequence (seed 1000) is never trained on.
    """
    seed = 2000 + 1_000_000 * run_seed + 10_000 * worker + episode % 10_000
    if seed == TEST_SEED or run_seed < 0:
        raise ValueError(f"run seed {run_seed} must be >= 0")
    return seed


@dataclass
class Rollout:
    """``n`` transitions of one worker, as tensors (time is the batch dimension)."""

    main: torch.Tensor  # (T, ...) s_t
    motion: torch.Tensor | None  # (T, 36) for A_J
    next_main: torch.Tensor  # (T, ...) s_{t+1} (the final observation at an episode end)
    actions: torch.Tensor  # (T, 6) int64 category indices
    extrinsic: torch.Tensor  # (T,) r_e
    ended: torch.Tensor  # (T,) bool, the episode ended with this transition
    starts: torch.Tensor  # (T,) bool, s_t is an episode's first observation
    next_values: torch.Tensor  # (T,) V(s_{t+1}) where needed (ends, last step), else 0
    initial_state: tuple[torch.Tensor, torch.Tensor] | None
    frames: int  # environment frames covered (decisions x action_repeat, fewer at ends)


@dataclass
class EpisodeStats:
    """Totals of one finished training episode."""

    seed: int
    frames: int
    extrinsic: float


@dataclass
class EnvStream:
    """A worker's endless sequence of training episodes on training seeds."""

    algorithm: str
    factory: EnvFactory
    scene_config: Any
    frames: int
    run_seed: int
    worker: int
    episode: int = 0
    env: Any = None
    observation: Any = None
    starting: bool = True
    extrinsic: float = 0.0
    length: int = 0
    finished: list[EpisodeStats] = field(default_factory=list)

    def current(self) -> Any:
        """The observation to act on (opens the next episode when needed)."""
        if self.env is None:
            seed = training_seed(self.run_seed, self.worker, self.episode)
            self.env = self.factory(self.algorithm, seed, self.scene_config, self.frames)
            self.observation, _ = self.env.reset(seed=seed)
            self.starting, self.extrinsic, self.length = True, 0.0, 0
        return self.observation

    def step(
        self, moves_index: np.ndarray, repeat: int = 1, penalty_weight: float = 1.0
    ) -> tuple[Any, float, bool, bool, int]:
        """Hold an action for ``repeat`` frames (fewer at an episode end).

        ``penalty_weight`` < 1 gives back that share of A_J's jerk penalty in the returned
        reward (the penalty curriculum); the episode's own r_e keeps the full penalty.

        Returns ``(next observation, r_e summed over the frames, ended, terminated, frames)``.
        """
        total, frames, penalty = 0.0, 0, 0.0
        for _ in range(repeat):
            observation, reward, terminated, truncated, info = self.env.step(moves_index)
            total += float(reward)
            if self.algorithm == PENALISED_ALGORITHM:
                penalty += float(info.get("jerk_penalty", 0.0))
            frames += 1
            ended = bool(terminated or truncated)
            if ended:
                break
        self.extrinsic += total
        total += (1.0 - penalty_weight) * penalty
        self.length += frames
        self.starting = False
        if ended:
            seed = training_seed(self.run_seed, self.worker, self.episode)
            self.finished.append(EpisodeStats(seed, self.length, self.extrinsic))
            self.env.close()
            self.env = None
            self.episode += 1
        else:
            self.observation = observation
        return observation, total, ended, bool(terminated), frames


def _value(agent: CuriosityAgent, layout: ObservationLayout, observation: Any, state: Any) -> float:
    main, motion = observation_to_tensors(observation, layout)
    with torch.no_grad():
        return float(agent.policy(main, motion, state)[1][0])


def collect_rollout(
    agent: CuriosityAgent,
    stream: EnvStream,
    layout: ObservationLayout,
    n_steps: int,
    state: Any,
    generator: torch.Generator,
    action_repeat: int = 1,
    penalty_weight: float = 1.0,
) -> tuple[Rollout, Any]:
    """Take ``n_steps`` decisions with ``agent``, each held ``action_repeat`` frames.

    ``penalty_weight`` is the share of A_J's jerk penalty in the rewards (the curriculum).

    Returns the rollout (one transition per decision) and the LSTM state.
    """
    mains, motions, next_mains, actions, rewards, ends, starts, next_values = ([] for _ in range(8))
    initial_state = state
    frame_count = 0
    for step in range(n_steps):
        observation = stream.current()
        if stream.starting:
            state = agent.policy.initial_state()
            if step == 0:
                initial_state = state
        main, motion = observation_to_tensors(observation, layout)
        with torch.no_grad():
            logits, _, state = agent.policy(main, motion, state)
        action = sample_actions(logits, generator)[0]
        starts.append(stream.starting)
        next_observation, reward, ended, terminated, frames = stream.step(
            action.numpy(), action_repeat, penalty_weight
        )
        frame_count += frames
        next_main, _ = observation_to_tensors(next_observation, layout)
        mains.append(main)
        motions.append(motion)
        next_mains.append(next_main)
        actions.append(action)
        rewards.append(reward)
        ends.append(ended)
        bootstrap = 0.0
        if (
            ended and not terminated or not ended and step == n_steps - 1
        ):  # a time limit: the future still has value
            bootstrap = _value(agent, layout, next_observation, state)
        next_values.append(bootstrap)
    rollout = Rollout(
        main=torch.cat(mains),
        motion=torch.cat(motions) if motions[0] is not None else None,
        next_main=torch.cat(next_mains),
        actions=torch.stack(actions),
        extrinsic=torch.tensor(rewards, dtype=torch.float32),
        ended=torch.tensor(ends),
        starts=torch.tensor(starts),
        next_values=torch.tensor(next_values, dtype=torch.float32),
        initial_state=initial_state,
        frames=frame_count,
    )
    if state is not None:
        state = (state[0].detach(), state[1].detach())
    return rollout, state


def advantages_and_returns(
    rewards: torch.Tensor,
    values: torch.Tensor,
    next_values: torch.Tensor,
    ended: torch.Tensor,
    discount: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE advantages and the critic targets over one rollout (all inputs detached, (T,)).

    ``V(s_{t+1})`` is ``values[t+1]`` inside an episode and ``next_values[t]`` at an
    episode end or the rollout's last step (0 for a true terminal state).
    """
    steps = rewards.shape[0]
    advantages = torch.zeros(steps)
    running = 0.0
    for t in reversed(range(steps)):
        inside = t + 1 < steps and not bool(ended[t])
        following = values[t + 1] if inside else next_values[t]
        delta = rewards[t] + discount * following - values[t]
        running = delta + (discount * gae_lambda * running if inside else 0.0)
        advantages[t] = running
    return advantages, advantages + values


@dataclass
class UpdateStats:
    """Losses and rewards of one update (means per frame where it says so)."""

    frames: int
    extrinsic: float  # mean r_e per frame
    intrinsic: float  # mean r_i per decision (one per action_repeat frames)
    policy_loss: float
    value_loss: float
    entropy: float  # mean per frame, summed over the 6 axes
    inverse_loss: float
    forward_loss: float
    grad_norm: float


def rollout_loss(
    agent: CuriosityAgent,
    rollout: Rollout,
    config: TrainingConfig,
    entropy_coef: float | None = None,
) -> tuple[torch.Tensor, UpdateStats]:
    """The A3C + ICM loss of one rollout and its statistics.

    ``entropy_coef`` overrides ``config.entropy_coef`` (the annealed value of the frame the
    run has reached, :meth:`TrainingConfig.entropy_coef_at`).
    """
    if entropy_coef is None:
        entropy_coef = config.entropy_coef
    logits, values = agent.policy.forward_sequence(
        rollout.main, rollout.motion, rollout.initial_state, rollout.starts
    )
    curiosity = agent.icm(rollout.main, rollout.next_main, rollout.actions)
    intrinsic = curiosity.intrinsic_reward
    if config.intrinsic_reward_clip > 0:
        intrinsic = intrinsic.clamp(max=config.intrinsic_reward_clip)
    rewards = rollout.extrinsic * config.extrinsic_reward_scale + intrinsic
    advantages, returns = advantages_and_returns(
        rewards,
        values.detach(),
        rollout.next_values,
        rollout.ended,
        config.discount,
        config.gae_lambda,
    )
    # Optional (off by default): scale the policy term's advantages per rollout (the critic
    # still fits raw returns). It was meant to keep the entropy bonus in proportion to the
    # dense r_e, but in round 1 it collapsed the policy faster (docs/training.md).
    policy_advantages = advantages
    if config.normalize_advantages and advantages.numel() > 1:
        policy_advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    log_probs = torch.log_softmax(logits, dim=-1)
    chosen = log_probs.gather(2, rollout.actions.unsqueeze(2)).squeeze(2).sum(dim=1)
    entropy = -(log_probs.exp() * log_probs).sum(dim=(1, 2))
    policy_loss = -(chosen * policy_advantages).sum() - entropy_coef * entropy.sum()
    value_loss = 0.5 * (returns - values).pow(2).sum()
    icm_loss = (
        1 - config.icm_forward_weight
    ) * curiosity.inverse_loss + config.icm_forward_weight * curiosity.forward_loss
    loss = config.icm_policy_weight * (policy_loss + config.value_coef * value_loss) + icm_loss
    stats = UpdateStats(
        frames=rollout.frames,
        extrinsic=float(rollout.extrinsic.sum()) / max(rollout.frames, 1),
        intrinsic=float(intrinsic.mean()),
        policy_loss=policy_loss.item(),
        value_loss=value_loss.item(),
        entropy=entropy.mean().item(),
        inverse_loss=curiosity.inverse_loss.item(),
        forward_loss=curiosity.forward_loss.item(),
        grad_norm=0.0,
    )
    return loss, stats


def push_gradients(
    local: nn.Module, shared: nn.Module, optimizer: torch.optim.Optimizer, grad_clip: float
) -> float:
    """Clip ``local``'s gradients, hand them to ``shared``'s parameters and step ``optimizer``.

    Returns the gradient norm before clipping.
    """
    norm = float(nn.utils.clip_grad_norm_(local.parameters(), grad_clip))
    for local_parameter, shared_parameter in zip(
        local.parameters(), shared.parameters(), strict=True
    ):
        shared_parameter.grad = (
            None if local_parameter.grad is None else local_parameter.grad.clone()
        )
    optimizer.step()
    return norm


@dataclass
class WorkerSpec:
    """Everything (picklable) one worker process needs besides the shared objects."""

    algorithm: str
    config: TrainingConfig
    scene_config: Any
    env_factory: EnvFactory
    run_seed: int
    worker: int
    target_frames: int


@dataclass
class SharedRun:
    """The objects every worker shares with the trainer process."""

    agent: CuriosityAgent
    optimizer: SharedAdam
    frames: Any  # multiprocessing.Value('q'): frames trained so far (all workers)
    stop: Any  # multiprocessing.Event: set to stop the workers
    messages: Any  # multiprocessing.Queue of ("update" | "episode" | "error", worker, payload)
    contributions: Any  # multiprocessing.Array('d'): per worker, sum of pushed gradient norms
    lock: Any  # multiprocessing.Lock around the shared optimizer step


def run_worker(spec: WorkerSpec, shared: SharedRun) -> None:
    """Body of one A3C worker process: update the shared agent until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the trainer process handles Ctrl-C
    torch.set_num_threads(1)
    try:
        _worker_loop(spec, shared)
    except Exception as error:  # reported to the trainer, which raises it
        shared.messages.put(("error", spec.worker, f"{type(error).__name__}: {error}"))
        raise


def _worker_loop(spec: WorkerSpec, shared: SharedRun) -> None:
    config = spec.config
    layout = observation_layout(spec.algorithm)
    torch.manual_seed(spec.run_seed * 1000 + spec.worker)
    generator = torch.Generator().manual_seed(spec.run_seed * 1000 + spec.worker)
    local = CuriosityAgent(layout, config)
    stream = EnvStream(
        spec.algorithm,
        spec.env_factory,
        spec.scene_config,
        config.episode_frames,
        spec.run_seed,
        spec.worker,
    )
    state = None
    trainer = os.getppid()
    while not shared.stop.is_set() and shared.frames.value < spec.target_frames:
        if os.getppid() != trainer:  # the trainer died (SIGKILL): do not run on as an orphan
            return
        local.load_state_dict(shared.agent.state_dict())
        rollout, state = collect_rollout(
            local,
            stream,
            layout,
            config.n_steps,
            state,
            generator,
            config.action_repeat,
            config.motion_penalty_weight_at(shared.frames.value),
        )
        loss, stats = rollout_loss(
            local, rollout, config, config.entropy_coef_at(shared.frames.value)
        )
        local.zero_grad(set_to_none=True)
        loss.backward()
        with shared.lock:
            stats.grad_norm = push_gradients(
                local, shared.agent, shared.optimizer, config.grad_clip
            )
        shared.contributions[spec.worker] += stats.grad_norm
        with shared.frames.get_lock():
            shared.frames.value += stats.frames
        shared.messages.put(("update", spec.worker, stats))
        for episode in stream.finished:
            shared.messages.put(("episode", spec.worker, episode))
        stream.finished.clear()
