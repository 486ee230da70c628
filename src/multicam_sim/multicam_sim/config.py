"""One typed, validated configuration for the scene, the state and the reward.

Every number of docs/spec.md sections 1-3 lives here as a default. Paper symbols map to
names once, here:

==================  ==============================  =====================================
paper / SPEC        field                           meaning
==================  ==============================  =====================================
fps                 ``fps``                         frame rate (frames per second)
kappa_p             ``grid_rows * grid_cols``       tissue points (19200)
kappa_r             ``view_intensity``              R-channel step per viewing camera
tau_g               ``staleness_tau_frames``        G-channel staleness time constant
sigma_b             ``tool_weight_sigma_mm``        B-channel tool-weight width
k1, k2, k3          ``reward_weights``              extrinsic reward balancing weights
kappa_m             ``motion_penalty_scale``        jerk penalty severity (A_J)
H, R_w, b(t)        ``wall_height_mm``, ...         abdominal wall dome and breathing
==================  ==============================  =====================================

A bad value raises :class:`ConfigError`, whose message names the parameter, the value and
why it was refused.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from multicam_common.errors import ParameterError, StartupError
from multicam_common.units import DEFAULT_FPS
from multicam_sim.errors import MulticamSimError


class ConfigError(MulticamSimError, StartupError):
    """A configuration value is missing, of the wrong type or out of range."""

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(f"invalid parameter {name}={value!r}: {reason}")
        self.name = name
        self.value = value
        self.reason = reason


def _positive(name: str, value: float) -> None:
    if not math.isfinite(value) or value <= 0:
        raise ConfigError(name, value, "must be a finite number > 0")


def _non_negative(name: str, value: float) -> None:
    if not math.isfinite(value) or value < 0:
        raise ConfigError(name, value, "must be a finite number >= 0")


@dataclass(frozen=True)
class SceneConfig:
    """Scene, state and reward parameters (mm, frames; see docs/spec.md)."""

    # --- timing --------------------------------------------------------------------------
    fps: float = DEFAULT_FPS
    frames: int = 1000

    # --- tissue patch (SPEC 1) -------------------------------------------------------------
    grid_rows: int = 120
    grid_cols: int = 160
    pitch_mm: float = 0.5
    organ_bumps: tuple[int, int] = (2, 3)
    organ_bump_height_mm: tuple[float, float] = (4.0, 8.0)
    organ_bump_sigma_mm: tuple[float, float] = (8.0, 16.0)
    breathing_hz: float = 0.25
    breathing_amplitude_mm: float = 3.0
    heartbeat_hz: float = 1.2
    heartbeat_amplitude_mm: float = 0.8
    heartbeat_sigma_mm: float = 10.0

    # --- abdominal wall (SPEC 1) -----------------------------------------------------------
    wall_height_mm: float = 100.0
    wall_radius_mm: float = 250.0
    wall_breathing_mm: float = 5.0

    # --- tool (SPEC 1) ---------------------------------------------------------------------
    tool_radius_mm: float = 2.5
    tool_pivot_mm: tuple[float, float] = (-75.0, -60.0)
    tool_hover_mm: tuple[float, float] = (2.0, 10.0)
    tool_palpation_period_s: tuple[float, float] = (3.0, 5.0)
    tool_palpation_duration_s: float = 1.0
    tool_indent_depth_mm: tuple[float, float] = (1.5, 4.0)
    tool_indent_sigma_mm: float = 4.0
    tool_x_travel_mm: tuple[float, float] = (-22.0, 22.0)
    tool_y_wander_mm: float = 12.0

    # --- cameras (SPEC 1) ------------------------------------------------------------------
    fov_half_angle_deg: float = 15.0
    depth_min_mm: float = 10.0
    depth_max_mm: float = 250.0
    start_radius_mm: float = 15.0
    start_angle_deg: float = 90.0
    workspace_x_mm: float = 60.0
    workspace_y_mm: float = 50.0
    min_separation_mm: float = 12.0
    max_step_mm: float = 1.0

    # --- visibility: self-occlusion depth buffer ------------------------------------------
    occlusion_bin_rad: float = 0.008
    occlusion_tolerance_mm: float = 1.5

    # --- state (SPEC 2) --------------------------------------------------------------------
    view_intensity: int = 50
    staleness_tau_frames: float = 30.0
    tool_weight_sigma_mm: float = 10.0

    # --- reward (SPEC 3) -------------------------------------------------------------------
    reward_weights: tuple[float, float, float] = (0.5, 0.25, 0.25)
    # kappa_m: the paper's 0.2 is in units it does not state; in ours (mm/frame^3) it makes
    # one start or stop cost ~0.8 against gains of ~0.01-0.03 per frame, and every learner
    # held still. 5 is the calibrated value the shipped jerk was trained with (docs/spec.md).
    motion_penalty_scale: float = 5.0
    jerk_smoothing_frames: int = 4

    def __post_init__(self) -> None:
        self._coerce_and_validate()

    # ----------------------------------------------------------------------------------------
    @property
    def dt_s(self) -> float:
        """Frame period in seconds."""
        return 1.0 / self.fps

    @property
    def n_points(self) -> int:
        """kappa_p, the number of tissue points."""
        return self.grid_rows * self.grid_cols

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every parameter (tuples as lists), for JSON / YAML / checkpoints."""
        out = {}
        for f in fields(self):
            if f.name.startswith("_"):
                continue
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SceneConfig:
        """Build from a dict; unknown keys are an error (a typo must not pass silently)."""
        known = {f.name for f in fields(cls) if not f.name.startswith("_")}
        for key in values:
            if key not in known:
                raise ConfigError(key, values[key], "unknown parameter")
        return cls(**values)

    def replace(self, **changes: Any) -> SceneConfig:
        """A copy with some parameters changed (validated)."""
        return SceneConfig.from_dict({**self.to_dict(), **changes})

    # ----------------------------------------------------------------------------------------
    def _coerce_and_validate(self) -> None:
        for f in fields(self):
            if f.name.startswith("_"):
                continue
            value = getattr(self, f.name)
            default = f.default
            try:
                if isinstance(default, bool):
                    coerced = bool(value)
                elif isinstance(default, int):
                    if isinstance(value, float) and not value.is_integer():
                        raise ConfigError(f.name, value, "must be a whole number")
                    if isinstance(value, bool) or not isinstance(value, (int, float)):
                        raise ConfigError(f.name, value, "must be a whole number")
                    coerced = int(value)
                elif isinstance(default, float):
                    if isinstance(value, bool) or not isinstance(value, (int, float)):
                        raise ConfigError(f.name, value, "must be a number")
                    coerced = float(value)
                elif isinstance(default, tuple):
                    if not isinstance(value, (tuple, list)) or len(value) != len(default):
                        raise ConfigError(
                            f.name, value, f"must be a list of {len(default)} numbers"
                        )
                    kind = type(default[0])
                    for item in value:
                        if isinstance(item, bool) or not isinstance(item, (int, float)):
                            raise ConfigError(f.name, value, "must contain numbers only")
                        if kind is int and float(item) != int(item):
                            raise ConfigError(f.name, value, "must contain whole numbers")
                    coerced = tuple(kind(item) for item in value)
                else:
                    coerced = value
            except (TypeError, ValueError) as error:
                if isinstance(error, ConfigError):
                    raise
                raise ConfigError(f.name, value, str(error)) from error
            object.__setattr__(self, f.name, coerced)
        self._check_ranges()

    def _check_ranges(self) -> None:
        for name in (
            "fps",
            "pitch_mm",
            "breathing_hz",
            "heartbeat_hz",
            "heartbeat_sigma_mm",
            "wall_height_mm",
            "wall_radius_mm",
            "tool_radius_mm",
            "tool_palpation_duration_s",
            "tool_indent_sigma_mm",
            "depth_max_mm",
            "max_step_mm",
            "occlusion_bin_rad",
            "staleness_tau_frames",
            "tool_weight_sigma_mm",
            "motion_penalty_scale",
            "workspace_x_mm",
            "workspace_y_mm",
        ):
            _positive(name, getattr(self, name))
        for name in (
            "breathing_amplitude_mm",
            "heartbeat_amplitude_mm",
            "wall_breathing_mm",
            "tool_y_wander_mm",
            "depth_min_mm",
            "min_separation_mm",
            "start_radius_mm",
            "occlusion_tolerance_mm",
        ):
            _non_negative(name, getattr(self, name))
        for name in ("frames", "grid_rows", "grid_cols", "jerk_smoothing_frames"):
            if getattr(self, name) < 1:
                raise ConfigError(name, getattr(self, name), "must be >= 1")
        for name in (
            "organ_bumps",
            "organ_bump_height_mm",
            "organ_bump_sigma_mm",
            "tool_hover_mm",
            "tool_palpation_period_s",
            "tool_indent_depth_mm",
            "tool_x_travel_mm",
        ):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high)) or low > high:
                raise ConfigError(name, [low, high], "must be a finite [low, high] range")
        if self.organ_bumps[0] < 0:
            raise ConfigError("organ_bumps", list(self.organ_bumps), "counts must be >= 0")
        for name in ("organ_bump_sigma_mm", "tool_palpation_period_s"):
            if getattr(self, name)[0] <= 0:
                raise ConfigError(name, list(getattr(self, name)), "must be > 0")
        if not 0 < self.fov_half_angle_deg < 90:
            raise ConfigError("fov_half_angle_deg", self.fov_half_angle_deg, "must be in (0, 90)")
        if self.depth_min_mm >= self.depth_max_mm:
            raise ConfigError("depth_min_mm", self.depth_min_mm, "must be below depth_max_mm")
        if not 0 < self.view_intensity <= 85:
            raise ConfigError(
                "view_intensity",
                self.view_intensity,
                "must be in (0, 85] so that three views fit in a uint8 channel",
            )
        weights = self.reward_weights
        if any(not 0.0 < w < 1.0 for w in weights) or abs(sum(weights) - 1.0) > 1e-9:
            raise ConfigError(
                "reward_weights", list(weights), "each must be in (0, 1) and they must sum to 1"
            )
        if self.wall_height_mm - self.wall_breathing_mm <= max(self.organ_bump_height_mm):
            raise ConfigError("wall_height_mm", self.wall_height_mm, "wall must stay above tissue")
        if 2 * self.start_radius_mm * math.sin(math.pi / 3) < self.min_separation_mm:
            raise ConfigError(
                "min_separation_mm",
                self.min_separation_mm,
                "larger than the sides of the start triangle (start_radius_mm * sqrt(3))",
            )
        if self.start_radius_mm > min(self.workspace_x_mm, self.workspace_y_mm):
            raise ConfigError("start_radius_mm", self.start_radius_mm, "start outside workspace")


def config_fields() -> list[dataclasses.Field]:
    """The public fields of :class:`SceneConfig` (for CLIs and ROS parameter declarations)."""
    return [f for f in fields(SceneConfig) if not f.name.startswith("_")]


# YAML 1.1 (PyYAML) reads "3e-4" or "1E3" as a string: a float needs a dot there.
_EXPONENT_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)[eE][+-]?\d+")


def yaml_numbers(value: Any) -> Any:
    """``value`` as loaded by PyYAML, with exponent numbers like ``"3e-4"`` made floats.

    Lists and mappings are converted element by element; anything else is returned as is.
    """
    if isinstance(value, str) and _EXPONENT_NUMBER.fullmatch(value.strip()):
        return float(value)
    if isinstance(value, list):
        return [yaml_numbers(item) for item in value]
    if isinstance(value, dict):
        return {key: yaml_numbers(item) for key, item in value.items()}
    return value


def scene_config_file(path: str) -> SceneConfig:
    """The scene config from a YAML file of overrides ('' = defaults): a node's
    ``config_file`` parameter.

    Raises:
        ParameterError: the file is missing or is not a mapping.
        ConfigError: a value in it is invalid.
    """
    overrides: dict[str, Any] = {}
    if path:
        try:
            loaded = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as error:
            raise ParameterError(
                f"parameter config_file={path!r}: cannot read it ({error})"
            ) from None
        if not isinstance(loaded, dict | None):
            raise ParameterError(
                f"parameter config_file={path!r}: must hold a mapping of overrides"
            )
        overrides = yaml_numbers(loaded or {})
    return SceneConfig.from_dict(overrides)
