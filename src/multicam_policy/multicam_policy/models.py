"""Networks of the learned algorithms: encoders, the actor-critic and its observation layout.

The 2D states (SPEC 2) go through a conv encoder like the ICM paper's (Pathak et al. 2017):
4 conv layers of ``conv_channels`` 3x3 filters, stride 2, ELU, then ``hidden_units``
units (optionally an LSTM). To keep a CPU core fast the 120 x 160 input is first
average-pooled by ``image_downsample`` (2 -> 60 x 80) inside the model; only the channels
an algorithm sees are fed (c1: R, c2: R G, c3 / jerk: R G B). A_Q's 90 keypoint
coordinates go through an MLP. A_J also gets the last six applied moves (6 x 6, mm), the
history its jerk penalty depends on (SPEC 4). With ``repeat_move_logit`` > 0, A_J's
logits also get a fixed bonus on each axis's last applied move: a stochastic policy then
keeps its velocity for several decisions instead of resampling it every decision, so it
can explore without paying the jerk penalty on every decision (docs/training.md).

The action head is factorised: 6 independent 3-way categoricals, one per axis
(dx_1, dy_1, ..., dy_3); category k means a move of k - 1 mm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from multicam_common.errors import ObservationError
from multicam_common.names import OBSERVATION_KIND
from multicam_policy.config import TrainingConfig, TrainingConfigError, check_algorithm

AXES = 6
CHOICES = 3
IMAGE_SHAPE = (120, 160, 3)
MOTION_SHAPE = (6, 6)
MOTION_INPUTS = 36  # the motion history, flattened; then the 6 wall coordinates
POSITION_INPUTS = 6
POSITION_SCALE_MM = 50.0  # wall coordinates enter the network as mm / 50 (about +-1)
KEYPOINTS = 90

_CHANNELS = {"image_r": (0,), "image_rg": (0, 1), "image_rgb": (0, 1, 2)}


@dataclass(frozen=True)
class ObservationLayout:
    """What a policy reads: the observation kind and the shapes and channels it uses."""

    algorithm: str
    kind: str
    image_shape: tuple[int, int, int] | None
    image_channels: tuple[int, ...]
    motion_shape: tuple[int, int] | None
    keypoints: int | None

    @property
    def is_image(self) -> bool:
        """True for the 2D-state algorithms."""
        return self.image_shape is not None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, not tuples) for a checkpoint."""
        return {
            "algorithm": self.algorithm,
            "kind": self.kind,
            "image_shape": list(self.image_shape) if self.image_shape else None,
            "image_channels": list(self.image_channels),
            "motion_shape": list(self.motion_shape) if self.motion_shape else None,
            "keypoints": self.keypoints,
        }


def observation_layout(algorithm: str) -> ObservationLayout:
    """The observation layout of a learned algorithm (docs/architecture.md, env)."""
    kind = OBSERVATION_KIND[check_algorithm(algorithm)]
    if kind == "keypoints":
        return ObservationLayout(algorithm, kind, None, (), None, KEYPOINTS)
    image_kind = "image_rgb" if kind == "image_motion" else kind
    motion = MOTION_SHAPE if kind == "image_motion" else None
    return ObservationLayout(algorithm, kind, IMAGE_SHAPE, _CHANNELS[image_kind], motion, None)


def _expect(
    array: np.ndarray, shape: tuple[int, ...], what: str, layout: ObservationLayout
) -> None:
    if tuple(array.shape) != tuple(shape):
        raise ObservationError(
            f"{layout.algorithm} expects {what} of shape {tuple(shape)}, got {tuple(array.shape)}"
        )


def observation_to_tensors(
    observation: Any, layout: ObservationLayout
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Turn one environment observation into ``(main, motion)`` tensors with a batch of 1.

    ``main`` is the uint8 image (1, C, H, W) restricted to the used channels, or the float
    keypoints (1, 90); ``motion`` is (1, 42) float for A_J (the 36 moves, then the 6 wall
    coordinates / 50 mm; a network without ``position_input`` reads the first 36) and
    None otherwise.

    Raises:
        ObservationError: the observation does not match ``layout``.
    """
    motion = None
    if layout.kind == "keypoints":
        vector = np.asarray(observation, dtype=np.float32).reshape(-1)
        _expect(vector, (layout.keypoints,), "keypoints", layout)
        return torch.from_numpy(vector.copy()).unsqueeze(0), None
    if layout.motion_shape is not None:
        if not isinstance(observation, dict) or "image" not in observation:
            raise ObservationError(f"{layout.algorithm} expects a dict with image and motion")
        moves = np.asarray(observation["motion"], dtype=np.float32)
        _expect(moves, layout.motion_shape, "motion", layout)
        if "position" not in observation:
            raise ObservationError(f"{layout.algorithm} expects the cameras' position too")
        position = np.asarray(observation["position"], dtype=np.float32)
        _expect(position, (3, 2), "position", layout)
        inputs = np.concatenate([moves.reshape(-1), position.reshape(-1) / POSITION_SCALE_MM])
        motion = torch.from_numpy(inputs.astype(np.float32).reshape(1, -1))
        observation = observation["image"]
    image = np.asarray(observation)
    _expect(image, layout.image_shape, "an image", layout)
    if image.dtype != np.uint8:
        raise ObservationError(f"{layout.algorithm} expects a uint8 image, got {image.dtype}")
    used = image[:, :, list(layout.image_channels)]
    main = torch.from_numpy(np.ascontiguousarray(used.transpose(2, 0, 1))).unsqueeze(0)
    return main, motion


class ConvEncoder(nn.Module):
    """Average-pool, then 4 x (3x3 conv, stride 2, ELU), flattened (ICM paper encoder)."""

    def __init__(self, in_channels: int, channels: int, downsample: int) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.AvgPool2d(downsample)] if downsample > 1 else []
        previous = in_channels
        for _ in range(4):
            layers += [nn.Conv2d(previous, channels, 3, stride=2, padding=1), nn.ELU()]
            previous = channels
        layers.append(nn.Flatten())
        self.net = nn.Sequential(*layers)
        with torch.no_grad():
            probe = torch.zeros(1, in_channels, IMAGE_SHAPE[0], IMAGE_SHAPE[1])
            self.output_units = int(self.net(probe).shape[1])

    def forward(self, image_u8: torch.Tensor) -> torch.Tensor:
        """(B, C, 120, 160) uint8 (or float in [0, 255]) -> (B, output_units)."""
        return self.net(image_u8.float() / 255.0)


class MlpEncoder(nn.Module):
    """Two ELU layers over keypoint coordinates given in metres."""

    def __init__(self, inputs: int, units: int, scale_per_m: float) -> None:
        super().__init__()
        self.scale = scale_per_m
        self.net = nn.Sequential(
            nn.Linear(inputs, units), nn.ELU(), nn.Linear(units, units), nn.ELU()
        )
        self.output_units = units

    def forward(self, keypoints_m: torch.Tensor) -> torch.Tensor:
        """(B, 90) metres -> (B, units)."""
        return self.net(keypoints_m * self.scale)


def make_encoder(layout: ObservationLayout, config: TrainingConfig, units: int) -> nn.Module:
    """The conv encoder for image layouts, the MLP encoder (``units`` wide) for keypoints."""
    if layout.is_image:
        return ConvEncoder(
            len(layout.image_channels), config.conv_channels, config.image_downsample
        )
    return MlpEncoder(layout.keypoints, units, config.keypoint_scale_per_m)


class ActorCritic(nn.Module):
    """Encoder (+ motion history) -> ``hidden_units`` ELU (-> LSTM) -> 6 x 3 logits, value."""

    def __init__(self, layout: ObservationLayout, config: TrainingConfig) -> None:
        super().__init__()
        self.layout = layout
        self.encoder = make_encoder(layout, config, config.hidden_units)
        extra = 0
        if layout.motion_shape:
            extra = MOTION_INPUTS + (POSITION_INPUTS if config.position_input else 0)
        elif config.position_input:
            raise TrainingConfigError(
                "position_input", True, f"is for jerk, whose motion input {layout.algorithm} lacks"
            )
        self.motion_inputs = extra
        self.body = nn.Sequential(
            nn.Linear(self.encoder.output_units + extra, config.hidden_units), nn.ELU()
        )
        self.lstm = (
            nn.LSTMCell(config.hidden_units, config.hidden_units) if config.use_lstm else None
        )
        if config.repeat_move_logit > 0 and layout.motion_shape is None:
            raise TrainingConfigError(
                "repeat_move_logit",
                config.repeat_move_logit,
                f"needs the motion input, which {layout.algorithm} does not have (jerk only)",
            )
        self.repeat_move_logit = config.repeat_move_logit
        self.policy_head = nn.Linear(config.hidden_units, AXES * CHOICES)
        self.value_head = nn.Linear(config.hidden_units, 1)
        # Small initial logits: the untrained policy is close to uniform on every axis.
        nn.init.normal_(self.policy_head.weight, std=0.01)
        nn.init.zeros_(self.policy_head.bias)
        with torch.no_grad():  # category 1 of every axis is "hold" (a move of 0 mm)
            self.policy_head.bias[1::CHOICES] = config.initial_hold_logit

    def initial_state(self, batch: int = 1) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Zero LSTM state, or None without an LSTM."""
        if self.lstm is None:
            return None
        units = self.lstm.hidden_size
        return torch.zeros(batch, units), torch.zeros(batch, units)

    def forward(
        self,
        main: torch.Tensor,
        motion: torch.Tensor | None = None,
        state: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, tuple[torch.Tensor, torch.Tensor] | None]:
        """One step for a batch: ``(logits (B, 6, 3), value (B,), next LSTM state)``."""
        features = self.encoder(main)
        if motion is not None:
            features = torch.cat([features, motion[:, : self.motion_inputs]], dim=1)
        hidden = self.body(features)
        if self.lstm is not None:
            state = self.lstm(hidden, state)
            hidden = state[0]
        logits = self.policy_head(hidden).view(-1, AXES, CHOICES)
        if self.repeat_move_logit and motion is not None:
            logits = logits + self.repeat_move_logit * repeat_move_prior(motion)
        return logits, self.value_head(hidden).squeeze(1), state

    def forward_sequence(
        self,
        main: torch.Tensor,
        motion: torch.Tensor | None,
        state: tuple[torch.Tensor, torch.Tensor] | None,
        starts: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A rollout of T steps (batch = time): ``(logits (T, 6, 3), values (T,))``.

        ``starts[t]`` is True where step t begins a new episode (the LSTM state resets).
        Without an LSTM this is one batched forward pass.
        """
        if self.lstm is None:
            logits, values, _ = self.forward(main, motion)
            return logits, values
        outputs = []
        for t in range(main.shape[0]):
            if bool(starts[t]):
                state = self.initial_state()
            step_motion = motion[t : t + 1] if motion is not None else None
            logits, value, state = self.forward(main[t : t + 1], step_motion, state)
            outputs.append((logits, value))
        return torch.cat([o[0] for o in outputs]), torch.cat([o[1] for o in outputs])


def repeat_move_prior(motion: torch.Tensor) -> torch.Tensor:
    """One-hot (B, 6, 3) of each axis's last applied move, from the (B, 42) motion input.

    The newest move is the motion history's last row (inputs 30-35); a clamped
    (fractional) move counts as its nearest category, so a camera held at the workspace
    edge defaults to holding.
    """
    last = motion[:, MOTION_INPUTS - AXES : MOTION_INPUTS].round().clamp(-1, 1).long() + 1
    return nn.functional.one_hot(last, CHOICES).float()


def actions_to_moves(indices: torch.Tensor | np.ndarray) -> np.ndarray:
    """Category indices {0, 1, 2} -> moves {-1, 0, +1} mm as int8."""
    return (np.asarray(indices, dtype=np.int64) - 1).astype(np.int8)


def sample_actions(logits: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """Sample one category per axis: (B, 6, 3) logits -> (B, 6) int64 indices."""
    probs = torch.softmax(logits, dim=-1).reshape(-1, CHOICES)
    return torch.multinomial(probs, 1, generator=generator).view(logits.shape[0], AXES)
