"""Declared, validated node parameters, and the problem they select.

Every parameter has a descriptor (description, range or choices, read-only or not) so
``ros2 param describe`` documents it, and every one holds a value (an unset array is an empty
array of its type), so ``ros2 param get``/``dump`` and a bulk ``GetParameters`` answer for all of
them.  Values come from a params file (``config/params/*.yaml``) or ``--ros-args -p name:=value``;
an override naming no declared parameter (a typo: ``sampels``) is refused, listing the valid
names.  Parameters marked ``dynamic`` can be set at runtime (the node's on-set callback validates
them with :func:`validated`); the others are read-only.  An invalid value raises
:class:`ParameterError` with one line naming the parameter; the node's ``main()`` logs it and
exits with status 2.
"""

from __future__ import annotations

import array
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterValue
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.problem import ClassificationProblem
from ..domains.scenarios import SCENARIOS, load_problem, parse_overrides


class ParameterError(ValueError):
    """An invalid parameter value (one line, naming the parameter)."""


@dataclass(frozen=True)
class Spec:
    """One parameter: name, default (or ``Parameter.Type`` for an empty array), constraints."""

    name: str
    default: Any
    description: str
    low: float | None = None  # inclusive bounds of an integer or double
    high: float | None = None
    choices: tuple[str, ...] = ()
    dynamic: bool = False  # settable at runtime (else read-only)


def declare(node: Node, specs: tuple[Spec, ...]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their validated values; refuse unknown overrides.

    A double parameter also accepts an integer (``-p deadline:=1``).  An array left unset holds
    the empty array of its type (``Parameter.Type`` defaults), so that every parameter has a value.
    """
    values = {}
    for spec in specs:
        try:
            if isinstance(spec.default, Parameter.Type):
                value = _declare_array(node, spec)
            else:
                value = node.declare_parameter(spec.name, spec.default, _descriptor(spec)).value
        except ParameterException as err:
            raise ParameterError(f"parameter {spec.name}: {err}") from None
        values[spec.name] = validated(spec, value)
    refuse_unknown_overrides(node)
    return values


def _declare_array(node: Node, spec: Spec) -> Any:
    """Declare an array parameter holding the empty array of its type when no override sets it.

    rclpy infers no type from ``[]`` (it takes it for a byte array), so the parameter is declared
    dynamically typed, set to a typed empty array when unset, and then given its real descriptor
    (static type, read-only or not); an override ``[]`` becomes the typed empty array there too.
    """
    descriptor = _descriptor(spec)
    descriptor.read_only, descriptor.dynamic_typing = False, True
    value = node.declare_parameter(spec.name, None, descriptor).value
    if value is None:
        node.set_parameters([Parameter(spec.name, spec.default, [])])
    final = _descriptor(spec)
    final.type = spec.default.value
    empty = ParameterValue(type=spec.default.value) if not value else None
    node.set_descriptor(spec.name, final, alternative_value=empty)
    return node.get_parameter(spec.name).value


def refuse_unknown_overrides(node: Node) -> None:
    """:class:`ParameterError` when a params file or ``-p`` sets a parameter that ``node`` never declared.

    rclpy keeps the overrides of ``--ros-args`` and ``parameter_overrides`` in
    ``Node._parameter_overrides`` (no public accessor) and otherwise ignores the unknown ones.
    """
    unknown = sorted(name for name in node._parameter_overrides if not node.has_parameter(name))
    if unknown:
        valid = sorted(node.list_parameters([], 0).names)
        raise ParameterError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} for node "
                             f"{node.get_name()!r}; valid: {', '.join(valid)}")


def spec_defaults(specs: tuple[Spec, ...]) -> dict[str, Any]:
    """``name -> default`` of ``specs`` as :func:`declare` returns an unset value (arrays: ``()``)."""
    return {spec.name: () if isinstance(spec.default, Parameter.Type) else spec.default for spec in specs}


def params_file_values(path: Path, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` a ``--params-file`` gives the node ``node_name`` in the root
    namespace: its entries ``/**``, ``/**/NAME``, ``NAME`` and ``/NAME``, the later ones winning."""
    try:
        content = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ParameterError(f"params file {path}: {err}") from None
    merged: dict[str, Any] = {}
    for key in ("/**", f"/**/{node_name}", node_name, f"/{node_name}"):
        node = content.get(key) if isinstance(content, dict) else None
        values = node.get("ros__parameters") if isinstance(node, dict) else None
        merged.update(values if isinstance(values, dict) else {})
    return merged


def _is_double(spec: Spec) -> bool:
    return isinstance(spec.default, float)


def validated(spec: Spec, value: Any) -> Any:
    """``value`` checked against ``spec`` (arrays as tuples, integers as doubles where allowed)."""
    if isinstance(value, (list, tuple, array.array)):
        return tuple(value)
    if _is_double(spec):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"parameter {spec.name}: {value!r} is not a number")
        value = float(value)
    if spec.low is not None and not spec.low <= value <= spec.high:  # also rejects NaN
        raise ParameterError(f"parameter {spec.name}: {value!r} is outside [{spec.low:g}, {spec.high:g}]")
    if spec.choices and value not in spec.choices:
        raise ParameterError(f"parameter {spec.name}: {value!r} is not one of {', '.join(spec.choices)}")
    return value


def _descriptor(spec: Spec) -> ParameterDescriptor:
    """Description, read-only, and the range or choices as ``ros2 param describe`` shows them."""
    description = spec.description + (" (dynamic: applies from the next decision)" if spec.dynamic
                                       else " (read-only: set at start)")
    descriptor = ParameterDescriptor(description=description, read_only=not spec.dynamic,
                                     dynamic_typing=_is_double(spec))
    if spec.choices:
        descriptor.additional_constraints = "one of: " + ", ".join(spec.choices)
    elif spec.low is not None and _is_double(spec):
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.low is not None:
        descriptor.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return descriptor


#: Parameters that select the problem, shared by the simulator and the classifier.
PROBLEM_SPECS = (
    Spec("scenario", "intruder", "scenario name; ignored when model_path is set", choices=tuple(SCENARIOS)),
    Spec("model_path", "", "YAML model file (docs/model_format.md); empty: use the scenario"),
    Spec("overrides", Parameter.Type.STRING_ARRAY,
         "scenario/task settings as key=value, like `activeclass solve --set` (e.g. gamma=0.2)"),
)


def load_selected_problem(values: dict[str, Any], extra: dict[str, Any] | None = None) -> ClassificationProblem:
    """The problem named by the :data:`PROBLEM_SPECS` values, with ``extra`` overrides on top."""
    try:
        overrides = {**parse_overrides(list(values["overrides"])), **(extra or {})}
        return load_problem(values["model_path"] or values["scenario"], overrides)
    except ValueError as err:  # ModelError
        raise ParameterError(f"parameters scenario/model_path/overrides: {err}") from None
