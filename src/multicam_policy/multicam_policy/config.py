"""Hyperparameters of the learned algorithms: one config dataclass for all five (SPEC 4).

Every number that shapes training or the network lives here, with a help string, and the
whole config is written into every checkpoint (see :mod:`multicam_policy.checkpoint`).
The five algorithms share the class and its defaults (:func:`default_config`); they
differ in what they see, their observation layout (:mod:`multicam_policy.models`).
Paper / SPEC symbols map to names once, here:

====================  =======================  ==========================================
symbol                field                    meaning
====================  =======================  ==========================================
alpha (lr)            ``learning_rate``        shared Adam step size
gamma                 ``discount``             return discount (not the motion penalty!)
lambda (GAE)          ``gae_lambda``           generalised advantage estimation lambda
beta (entropy)        ``entropy_coef``         entropy bonus weight
value coef            ``value_coef``           critic loss weight
n                     ``n_steps``              rollout length per update
clip                  ``grad_clip``            global gradient-norm clip
beta (ICM)            ``icm_forward_weight``   forward vs inverse loss, (1-b) L_I + b L_F
lambda (ICM)          ``icm_policy_weight``    policy vs ICM loss, lambda L_policy + L_ICM
eta                   ``icm_eta``              r_i = eta / 2 ||phi_hat - phi||^2
====================  =======================  ==========================================
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from multicam_common.names import LEARNED_ALGORITHMS
from multicam_policy.errors import MulticamPolicyError

# The one algorithm whose reward has the motion penalty (SPEC 3), and so kappa_m.
PENALISED_ALGORITHM = "jerk"


class TrainingConfigError(MulticamPolicyError, ValueError):
    """A training hyperparameter is unknown, of the wrong type or out of range."""

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(f"invalid training parameter {name}={value!r}: {reason}")
        self.name = name
        self.value = value
        self.reason = reason


def _help(text: str, default: Any) -> Any:
    """A dataclass field whose help string is kept in its metadata."""
    return field(default=default, metadata={"help": text})


@dataclass(frozen=True)
class TrainingConfig:
    """A3C + ICM hyperparameters shared by all learned algorithms (SPEC 4 defaults)."""

    # --- A3C --------------------------------------------------------------------------------
    learning_rate: float = _help(
        "shared Adam learning rate (SPEC reference 1e-4; see docs/training.md)", 3e-4
    )
    discount: float = _help(
        "return discount gamma (SPEC reference 0.99; see docs/training.md)", 0.9
    )
    gae_lambda: float = _help("GAE lambda (1.0 = plain n-step returns)", 1.0)
    entropy_coef: float = _help("entropy bonus weight (SPEC reference 0.01)", 0.02)
    entropy_coef_final: float = _help(
        "entropy bonus weight reached after entropy_anneal_frames (linear from entropy_coef)",
        0.0,
    )
    entropy_anneal_frames: int = _help(
        "frames (all workers) over which the entropy bonus anneals; 0 = constant entropy_coef",
        400_000,
    )
    value_coef: float = _help("critic (value) loss weight", 0.5)
    n_steps: int = _help("decisions per rollout before each update", 20)
    grad_clip: float = _help("global gradient-norm clip", 40.0)
    normalize_advantages: bool = _help(
        "scale each rollout's advantages to zero mean, unit std in the policy term", False
    )
    # --- ICM (Pathak et al. 2017) -------------------------------------------------------------
    icm_forward_weight: float = _help("ICM beta: (1-beta) inverse + beta forward loss", 0.2)
    icm_policy_weight: float = _help("ICM lambda: lambda * policy loss + ICM loss", 0.1)
    icm_eta: float = _help("ICM eta: r_i = eta/2 * ||phi_hat - phi||^2", 0.01)
    intrinsic_reward_clip: float = _help("upper bound on r_i per decision (0 = no bound)", 1.0)
    extrinsic_reward_scale: float = _help("factor on r_e before it enters the return", 1.0)
    motion_penalty_ramp_frames: int = _help(
        "frames (all workers) over which the jerk penalty's weight in the return rises "
        "linearly from 0 to 1 (a curriculum, A_J); 0 = the full penalty from the start",
        0,
    )
    # --- network ------------------------------------------------------------------------------
    hidden_units: int = _help("width of the policy's feature layer", 256)
    conv_channels: int = _help("filters in each of the 4 conv layers (images)", 32)
    image_downsample: int = _help("average-pool factor applied to the 120x160 input", 2)
    initial_hold_logit: float = _help(
        "initial bias of each axis's 'hold' (0 mm) logit; 0 = uniform start, 2 = P(hold) 0.79",
        0.0,
    )
    repeat_move_logit: float = _help(
        "fixed logit bonus for repeating, on each axis, the last applied move (A_J's motion "
        "input): 'keep the previous move' becomes the cheap default; 0 = none",
        0.0,
    )
    icm_feature_units: int = _help("ICM feature size phi(s) (keypoint MLP only)", 128)
    use_lstm: bool = _help("LSTM(hidden_units) after the encoder", False)
    position_input: bool = _help(
        "A_J also reads the cameras' wall coordinates (6 inputs, mm / 50): where it is, which "
        "the image shows only through the cameras' footprints (docs/spec.md deviations)",
        False,
    )
    keypoint_scale_per_m: float = _help("keypoint metres are multiplied by this", 20.0)
    # --- episodes -----------------------------------------------------------------------------
    episode_frames: int = _help("frames per training episode (a sequence is 1000)", 1000)
    action_repeat: int = _help(
        "frames each chosen action is held (frame skip); evaluation holds it as long", 4
    )
    # --- bookkeeping --------------------------------------------------------------------------
    default_frames: int = _help("training frames when --frames is not given", 400_000)
    log_every_frames: int = _help("frames between CSV rows / progress updates", 5_000)
    checkpoint_every_frames: int = _help("frames between periodic checkpoints", 50_000)

    def __post_init__(self) -> None:
        self._coerce_and_validate()

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every hyperparameter (for checkpoints and CSV headers)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TrainingConfig:
        """Build from a dict; an unknown key is an error (a typo must not pass silently)."""
        known = {f.name for f in fields(cls)}
        for key, value in values.items():
            if key not in known:
                raise TrainingConfigError(key, value, f"unknown for {cls.__name__}")
        return cls(**values)

    def replace(self, **changes: Any) -> TrainingConfig:
        """A validated copy with some hyperparameters changed."""
        return type(self).from_dict({**self.to_dict(), **changes})

    def entropy_coef_at(self, frames: int) -> float:
        """The entropy bonus weight after ``frames`` trained frames (all workers)."""
        if self.entropy_anneal_frames <= 0:
            return self.entropy_coef
        progress = min(max(frames, 0) / self.entropy_anneal_frames, 1.0)
        return self.entropy_coef + progress * (self.entropy_coef_final - self.entropy_coef)

    def motion_penalty_weight_at(self, frames: int) -> float:
        """The weight of the jerk penalty in the return after ``frames`` trained frames."""
        if self.motion_penalty_ramp_frames <= 0:
            return 1.0
        return min(max(frames, 0) / self.motion_penalty_ramp_frames, 1.0)

    @classmethod
    def help_strings(cls) -> dict[str, str]:
        """Field name -> help string."""
        return {f.name: f.metadata.get("help", "") for f in fields(cls)}

    def _coerce_and_validate(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(f.default, bool):
                if not isinstance(value, bool):
                    raise TrainingConfigError(f.name, value, "must be true or false")
            elif isinstance(f.default, int):
                if (
                    isinstance(value, bool)
                    or not isinstance(value, (int, float))
                    or (isinstance(value, float) and not value.is_integer())
                ):
                    raise TrainingConfigError(f.name, value, "must be a whole number")
                object.__setattr__(self, f.name, int(value))
            elif isinstance(f.default, float):
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise TrainingConfigError(f.name, value, "must be a number")
                if not math.isfinite(value):
                    raise TrainingConfigError(f.name, value, "must be finite")
                object.__setattr__(self, f.name, float(value))
        for name in (
            "learning_rate",
            "grad_clip",
            "keypoint_scale_per_m",
            "extrinsic_reward_scale",
        ):
            if getattr(self, name) <= 0:
                raise TrainingConfigError(name, getattr(self, name), "must be > 0")
        for name in ("discount", "gae_lambda", "icm_forward_weight"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise TrainingConfigError(name, getattr(self, name), "must be in [0, 1]")
        for name in (
            "entropy_coef",
            "entropy_coef_final",
            "entropy_anneal_frames",
            "value_coef",
            "icm_policy_weight",
            "icm_eta",
            "intrinsic_reward_clip",
            "motion_penalty_ramp_frames",
            "repeat_move_logit",
        ):
            if getattr(self, name) < 0:
                raise TrainingConfigError(name, getattr(self, name), "must be >= 0")
        for name in (
            "n_steps",
            "hidden_units",
            "conv_channels",
            "image_downsample",
            "action_repeat",
            "icm_feature_units",
            "episode_frames",
            "default_frames",
            "log_every_frames",
            "checkpoint_every_frames",
        ):
            if getattr(self, name) < 1:
                raise TrainingConfigError(name, getattr(self, name), "must be >= 1")
        if 120 % self.image_downsample or 160 % self.image_downsample:
            raise TrainingConfigError(
                "image_downsample", self.image_downsample, "must divide 120 and 160"
            )


def check_algorithm(algorithm: str) -> str:
    """Return ``algorithm`` if it is a learned one, else raise :class:`TrainingConfigError`."""
    if algorithm not in LEARNED_ALGORITHMS:
        raise TrainingConfigError(
            "algorithm", algorithm, f"learned algorithms are {', '.join(LEARNED_ALGORITHMS)}"
        )
    return algorithm


def default_config(algorithm: str) -> TrainingConfig:
    """The default hyperparameters of a learned algorithm.

    The five share one config class, and today its defaults: what sets them apart (the
    inputs and the encoder) is their observation layout,
    :func:`multicam_policy.models.observation_layout`, not a hyperparameter. An algorithm
    that needs other defaults gets them here.
    """
    check_algorithm(algorithm)
    return TrainingConfig()


# Fields added after the first checkpoints were written, with the value that reproduces
# how those checkpoints were trained (a round-1 checkpoint has a constant entropy bonus and
# a uniform start; it must not pick up the newer defaults on --resume).
ADDED_FIELDS: dict[str, Any] = {
    "entropy_coef_final": 0.0,
    "entropy_anneal_frames": 0,
    "initial_hold_logit": 0.0,
    "motion_penalty_ramp_frames": 0,
    "repeat_move_logit": 0.0,
    "position_input": False,
}


def config_from_dict(algorithm: str, values: dict[str, Any]) -> TrainingConfig:
    """The config of ``algorithm`` built from a (checkpoint) dict.

    A field the dict lacks because it predates the field takes its :data:`ADDED_FIELDS`
    value (how that checkpoint was trained), not today's default.
    """
    check_algorithm(algorithm)
    return TrainingConfig.from_dict({**ADDED_FIELDS, **values})
