"""The planner's settings (:class:`PlannerConfig`) and their text form, without the
planner's heavy imports: the launcher checks ``--planner-set`` before any node starts.
See :mod:`multicam_policy.planner` for what each setting does.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any

from multicam_policy.errors import MulticamPolicyError


class PlannerConfigError(MulticamPolicyError, ValueError):
    """A planner setting is unknown, of the wrong type or out of range."""

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(f"invalid planner setting {name}={value!r}: {reason}")
        self.name = name
        self.value = value
        self.reason = reason


_MAY_BE_ZERO = ("dwell_frames", "replan_while_moving")


def _help(text: str, default: Any) -> Any:
    return field(default=default, metadata={"help": text})


@dataclass(frozen=True)
class PlannerConfig:
    """The planner's settings (see the module docstring)."""

    reconstruct_weight: float = _help(
        "weight of the fraction seen by >= 2 cameras against the fraction seen by >= 1", 1.5
    )
    grid_stride: int = _help("plan on every n-th tissue point along each axis", 4)
    reach_mm: float = _help("largest offset per axis of a camera's target from where it is", 12.0)
    offset_step_mm: float = _help("lattice step of the target offsets (mm)", 4.0)
    decision_interval: int = _help("frames between decisions: moves start on multiples", 4)
    dwell_frames: int = _help("frames the cameras hold after arriving before the next plan", 30)
    min_gain: float = _help("predicted score gain over holding that is worth a move", 0.01)
    memory: int = _help("clouds the score averages over (the present one included)", 2)
    memory_every_frames: int = _help("frames between remembered clouds", 60)
    rounds: int = _help("coordinate-ascent rounds over the three cameras", 2)
    separation_margin_mm: float = _help(
        "targets keep the minimum separation plus this margin from each other", 1.0
    )
    stuck_frames: int = _help("frames without progress after which a target is given up", 8)
    replan_while_moving: int = _help(
        "1: plan afresh on every decision frame, moving or not (the plan is then a function "
        "of the present state alone); 0: walk to a target, and hold dwell_frames, before "
        "planning again",
        1,
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(f.default, int):
                if (
                    isinstance(value, bool)
                    or not isinstance(value, (int, float))
                    or (isinstance(value, float) and not value.is_integer())
                ):
                    raise PlannerConfigError(f.name, value, "must be a whole number")
                object.__setattr__(self, f.name, int(value))
                if getattr(self, f.name) < 1 and f.name not in _MAY_BE_ZERO:
                    raise PlannerConfigError(f.name, value, "must be >= 1")
            else:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise PlannerConfigError(f.name, value, "must be a number")
                if not math.isfinite(value) or value < 0:
                    raise PlannerConfigError(f.name, value, "must be a finite number >= 0")
                object.__setattr__(self, f.name, float(value))
        if self.replan_while_moving not in (0, 1):
            raise PlannerConfigError(
                "replan_while_moving", self.replan_while_moving, "must be 0 or 1"
            )
        if self.dwell_frames < 0:
            raise PlannerConfigError("dwell_frames", self.dwell_frames, "must be >= 0")
        if self.offset_step_mm <= 0:
            raise PlannerConfigError("offset_step_mm", self.offset_step_mm, "must be > 0")

    @classmethod
    def help_strings(cls) -> dict[str, str]:
        """Setting name -> help string."""
        return {f.name: f.metadata.get("help", "") for f in fields(cls)}

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def with_overrides(self, overrides: dict[str, Any]) -> PlannerConfig:
        """A copy with settings replaced; an unknown name is a :class:`PlannerConfigError`."""
        known = {f.name for f in fields(self)}
        for name in overrides:
            if name not in known:
                raise PlannerConfigError(
                    name, overrides[name], f"unknown setting; known: {', '.join(sorted(known))}"
                )
        return dataclasses.replace(self, **overrides)


def parse_settings(text: str) -> dict[str, Any]:
    """``"reconstruct_weight=2 dwell_frames=15"`` (spaces or commas between the pairs) ->
    ``{"reconstruct_weight": 2.0, "dwell_frames": 15}``; ``""`` -> ``{}``.

    Raises:
        PlannerConfigError: a pair is not NAME=VALUE or its value is not a number.
    """
    settings: dict[str, Any] = {}
    for pair in text.replace(",", " ").split():
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise PlannerConfigError(pair, pair, "not NAME=VALUE")
        try:
            number = float(value)
        except ValueError:
            raise PlannerConfigError(name, value, "must be a number") from None
        settings[name] = int(number) if number.is_integer() and "." not in value else number
    return settings
