"""Declared, read-only, validated node parameters, and the problem they select.

Every parameter has a descriptor (description, range or choices) so ``ros2 param describe``
documents it; values come from a params file (``config/params/*.yaml``) or
``--ros-args -p name:=value``.  An invalid value raises :class:`ParameterError` with one line
naming the parameter; the node's ``main()`` logs it and exits with status 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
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


def declare(node: Node, specs: tuple[Spec, ...]) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` (read-only) and return their validated values.

    A double parameter also accepts an integer (``-p deadline:=1``).
    """
    values = {}
    for spec in specs:
        try:
            value = node.declare_parameter(spec.name, spec.default, _descriptor(spec)).value
        except ParameterException as err:
            raise ParameterError(f"parameter {spec.name}: {err}") from None
        values[spec.name] = _validated(spec, value)
    return values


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


def _validated(spec: Spec, value: Any) -> Any:
    if value is None:  # an array declared by type and not set
        return ()
    if isinstance(value, (list, tuple)):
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
    descriptor = ParameterDescriptor(description=spec.description, read_only=True, dynamic_typing=_is_double(spec))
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
