"""Declared, described, range-checked ROS parameters for the multicam nodes.

Every node lists its parameters in one table of :class:`Param` rows (the shared ones,
``mode``, ``frames``, ..., from :func:`shared`) and declares it with
:func:`declare_table` (a managed node: :func:`declare_all`). Each row goes through
:func:`declare`, which attaches a
``ParameterDescriptor`` (description, integer / floating-point range, read-only flag) so
``ros2 param describe`` documents it and rclpy itself refuses an out-of-range value with a
reason. String parameters with a fixed set of values (``mode``, ``algorithm``, ...) are
checked by :func:`install_choice_check`, which rejects a bad value set at run time with
a reason naming the allowed values. A bad value given at start-up (``-p frames:=0``)
raises :class:`ParameterError`, and the node exits with that message.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from multicam_common.errors import ParameterError
from multicam_common.names import MODES, TEST_SEED

__all__ = [
    "SHARED",
    "Param",
    "ParameterError",
    "declare",
    "declare_all",
    "declare_table",
    "install_choice_check",
    "shared",
    "warn_unknown_parameters",
]


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    integer_range: tuple[int, int] | None = None,
    float_range: tuple[float, float] | None = None,
    choices: Sequence[str] | None = None,
    read_only: bool = False,
    ignore_override: bool = False,
) -> Any:
    """Declare ``name`` with a descriptor and return its (start-up) value.

    Args:
        node: the node that owns the parameter.
        name: the parameter's name.
        default: its default value (its type is the parameter's type).
        description: one line for ``ros2 param describe``.
        integer_range: inclusive (low, high) for an integer parameter.
        float_range: inclusive (low, high) for a double parameter.
        choices: the allowed values of a string parameter.
        read_only: the value is fixed once the node has started.
        ignore_override: take ``default`` whatever the command line or a params file says.

    Raises:
        ParameterError: the start-up value is of another type, or outside the range or
            choices (one line naming the parameter, the value and what it must be).
    """
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    constraints = []
    if integer_range is not None:
        descriptor.integer_range = [
            IntegerRange(from_value=integer_range[0], to_value=integer_range[1], step=1)
        ]
        constraints.append(f"integer in [{integer_range[0]}, {integer_range[1]}]")
    if float_range is not None:
        low, high = (float(value) for value in float_range)
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=low, to_value=high, step=0.0)
        ]
        constraints.append(f"number in [{low}, {high}]")
    if choices is not None:
        constraints.append("one of " + ", ".join(choices))
    descriptor.additional_constraints = "; ".join(constraints)
    try:
        value = node.declare_parameter(name, default, descriptor, ignore_override).value
    except InvalidParameterValueException as error:
        raise ParameterError(
            f"parameter {name}: {descriptor.additional_constraints} ({error})"
        ) from None
    except InvalidParameterTypeException:
        given = node._parameter_overrides[name].value  # what -p / a params file set
        expected = descriptor.additional_constraints or _TYPE_NAMES.get(type(default), "")
        hint = " (write it with a decimal point)" if isinstance(default, float) else ""
        raise ParameterError(
            f"parameter {name}={given!r} ({_TYPE_NAMES.get(type(given), type(given).__name__)}) "
            f"must be {_article(expected)}{hint}"
        ) from None
    if choices is not None and value not in choices:
        raise ParameterError(f"parameter {name}={value!r} must be one of {', '.join(choices)}")
    return value


@dataclass(frozen=True)
class Param:
    """One row of a node's parameter table: what :func:`declare` takes.

    ``limits`` is the inclusive (low, high) range of a number (an integer range for an
    integer default, a floating-point one for a float). A node reads most of its
    parameters once, at start-up, so a row is read-only unless it says ``read_only=False``
    (a timeout an operator may change in a running graph).
    """

    name: str
    default: Any
    description: str
    limits: tuple[float, float] | None = None
    choices: Sequence[str] | None = None
    read_only: bool = True


def declare_table(
    node: Node, table: Sequence[Param], choices: dict[str, Sequence[str]] | None = None
) -> dict[str, Any]:
    """Declare every row of ``table`` (``choices``: values known only at run time).

    A string row with choices also gets :func:`install_choice_check`.

    Returns:
        ``{name: start-up value}``.

    Raises:
        ParameterError: the first start-up value :func:`declare` refuses.
    """
    rows = _with_choices(table, choices)
    values = {row.name: _declare_row(node, row) for row in rows}
    _install_choices(node, rows)
    return values


def declare_all(
    node: Node,
    table: Sequence[Param],
    choices: dict[str, Sequence[str]] | None = None,
    prefix: str = "",
) -> tuple[dict[str, Any], dict[str, str]]:
    """:func:`declare_table` for a managed node: a refused start-up value is returned as
    a problem instead of raised. That parameter is declared with its default (so ``ros2
    param describe`` still shows it) and the node fails its ``configure`` with the reason.

    Returns:
        ``({name: value}, {name: problem})``, names without ``prefix``.
    """
    rows = _with_choices(table, choices)
    values: dict[str, Any] = {}
    problems: dict[str, str] = {}
    for row in rows:
        full = prefix + row.name
        try:
            values[row.name] = _declare_row(node, row, full)
        except ParameterError as error:
            problems[row.name] = str(error)
            if not node.has_parameter(full):
                _declare_row(node, row, full, ignore_override=True)
            values[row.name] = node.get_parameter(full).value
    _install_choices(node, rows, prefix)
    return values, problems


def _with_choices(table: Sequence[Param], choices: dict[str, Sequence[str]] | None) -> list[Param]:
    choices = choices or {}
    return [replace(row, choices=choices.get(row.name, row.choices)) for row in table]


def _declare_row(node: Node, row: Param, name: str = "", ignore_override: bool = False) -> Any:
    integer = isinstance(row.default, int) and not isinstance(row.default, bool)
    return declare(
        node,
        name or row.name,
        row.default,
        row.description,
        integer_range=row.limits if integer else None,
        float_range=None if integer else row.limits,
        choices=row.choices,
        read_only=row.read_only,
        ignore_override=ignore_override,
    )


def _install_choices(node: Node, rows: Sequence[Param], prefix: str = "") -> None:
    with_choices = {prefix + row.name: row.choices for row in rows if row.choices is not None}
    if with_choices:
        install_choice_check(node, with_choices)


_TYPE_NAMES = {
    bool: "a boolean",
    int: "an integer",
    float: "a number",
    str: "a string",
    list: "a list",
}


def _article(constraint: str) -> str:
    """``"integer in [0, 9]"`` -> ``"an integer in [0, 9]"`` (already-phrased kept)."""
    if constraint.startswith(("a ", "an ", "one of")):
        return constraint
    return ("an " if constraint[:1] in "aeiou" else "a ") + constraint


def warn_unknown_parameters(node: Node) -> list[str]:
    """Log a warning naming every parameter set for ``node`` (``-p``, a params file) that
    it does not have (rclpy ignores them silently); returns their names."""
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - set(node._parameters))
    for name in unknown:
        node.get_logger().warning(
            f"unknown parameter {name!r} ignored: {node.get_fully_qualified_name()} has "
            f"{', '.join(sorted(node._parameters))}"
        )
    return unknown


def install_choice_check(node: Node, choices: dict[str, Sequence[str]]) -> None:
    """Reject, with a reason, a run-time set of a string parameter to a value not in its choices."""

    def check(parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            allowed = choices.get(parameter.name)
            if allowed is not None and parameter.value not in allowed:
                return SetParametersResult(
                    successful=False,
                    reason=f"{parameter.name}={parameter.value!r} must be one of "
                    + ", ".join(allowed),
                )
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)


# The parameters several nodes share, declared the same way everywhere.
SHARED: dict[str, Param] = {
    row.name: row
    for row in (
        Param("mode", "lockstep", "lockstep or realtime (docs/ros_graph.md)", choices=MODES),
        Param(
            "frames",
            1000,
            "frames in the episode (0: realtime, until stopped)",
            limits=(0, 10_000_000),
        ),
        Param(
            "seed",
            TEST_SEED,
            f"surgical sequence / policy seed ({TEST_SEED} = the test sequence)",
            limits=(0, 2**31 - 1),
        ),
        Param("config_file", "", "YAML file of SceneConfig overrides ('' = defaults)"),
        Param(
            "observation_source",
            "",
            "take observations only from this node (fully qualified; the "
            "graph sets /multicam/sim_node); '' = any publisher",
        ),
    )
}


def shared(*names: str) -> tuple[Param, ...]:
    """The shared rows ``names`` (``mode``, ``frames``, ``seed``, ``config_file``,
    ``observation_source``) for a node's table."""
    return tuple(SHARED[name] for name in names)
