"""Declare a node's schema as ROS parameters: descriptors with ranges and choices, values checked once.

At start-up (:func:`declare_params`) the node's own command line is validated before any value is
used: the layered ``--params-file``/``-p`` values as rcl merges them, with every layering refused where
rcl would silently keep another value (``rrr3_ros.rcl_params``), checked against the schema exactly as
the offline runner checks the same files. The parameters are then declared with those values, typed by
the schema (an integer given for a double becomes a double), so ``ros2 param describe`` shows the
schema's types, ranges and choices.

At run time a set request is typed the same way before rclpy looks at it (``ros2 param set kp
"[30, 30, 30]"`` stores doubles; a string that rcl would read as numbers, such as ``"[1e9, 0.0, 0.0]"``
which ros2cli sends as a string, is read as numbers), then checked by the schema: out of range, not one
of the choices, read-only, or a restricted builtin (plant_node's ``use_sim_time``) is refused with the
reason.
"""

from __future__ import annotations

import array
from collections.abc import Callable, Mapping, Sequence
from typing import Any, overload

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from rrr3_ros.node_main import process_args
from rrr3_ros.param_spec import (
    BUILTIN_PARAMS,
    G,
    ParamError,
    ParamGroup,
    ParamSpec,
    ParamValue,
    command_line_values,
    constraint_text,
    validate_params,
)
from rrr3_ros.rcl_params import parse_value

_ARRAY_TYPES = {"float[]": Parameter.Type.DOUBLE_ARRAY, "int[]": Parameter.Type.INTEGER_ARRAY,
                "str[]": Parameter.Type.STRING_ARRAY}
_INT64 = 2**63 - 1


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor: meaning, read-only, range (also given in words with the choices and lengths)."""
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                            additional_constraints=constraint_text(spec))
    if spec.min is not None or spec.max is not None:
        if spec.kind in ("int", "int[]"):
            lo = -_INT64 if spec.min is None else int(spec.min)
            hi = _INT64 if spec.max is None else int(spec.max)
            d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=0)]
        else:
            lo_f = -1e308 if spec.min is None else float(spec.min)
            hi_f = 1e308 if spec.max is None else float(spec.max)
            d.floating_point_range = [FloatingPointRange(from_value=lo_f, to_value=hi_f, step=0.0)]
    return d


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, array.array | tuple) else value


def _same(a: Any, b: Any) -> bool:
    """Equal values of the same ROS type (NaN equal to NaN); an empty list equals 'no value'."""
    a, b = _plain(a), _plain(b)
    if a in (None, []) or b in (None, []):
        return a in (None, []) and b in (None, [])
    xs, ys = (a, b) if isinstance(a, list) and isinstance(b, list) else ([a], [b])
    return len(xs) == len(ys) and all(type(x) is type(y) and (x == y or (x != x and y != y))
                                      for x, y in zip(xs, ys, strict=True))


def startup_values(node: Node, specs: Sequence[ParamSpec]) -> dict[str, ParamValue]:
    """The node's parameter values, checked: its command line as rcl merges it, then the overrides rclpy
    holds (from the command line, or given to the Node in-process), which must agree with it."""
    name = node.get_name()
    cli = command_line_values(process_args(), name, node.get_fully_qualified_name())
    rcl = {k: _plain(p.value) for k, p in getattr(node, "_parameter_overrides", {}).items()
           if p.type_ != Parameter.Type.NOT_SET}
    for key in cli.keys() & rcl.keys():
        if not _same(cli[key], rcl[key]):
            raise ParamError(f"parameter '{name}.{key}': rcl resolved the command line to {rcl[key]!r}, the "
                             f"layers as written give {cli[key]!r}; set it in one place")
    return validate_params(specs, {**rcl, **cli}, name)


@overload
def declare_params(node: Node, schema: type[G]) -> G: ...
@overload
def declare_params(node: Node, schema: Sequence[ParamSpec]) -> dict[str, ParamValue]: ...


def declare_params(node: Node, schema: type[ParamGroup] | Sequence[ParamSpec]) -> Any:
    """Check the node's start-up values (ParamError naming the parameter), declare every parameter of the
    schema with its descriptor, and type and check later set requests.

    Returns the typed object for a schema class (``p.disturbance.constant``; it also reads by name,
    ``p["disturbance.constant"]``), or {name: value} for a plain sequence of specs.
    """
    specs = schema.specs() if isinstance(schema, type) else tuple(schema)
    values = startup_values(node, specs)
    for spec in specs:
        if spec.builtin:
            continue
        value = values[spec.name]
        initial: Any = _ARRAY_TYPES.get(spec.kind) if value == [] else value  # [] has no type of its own
        node.declare_parameter(spec.name, initial, descriptor(spec), ignore_override=True)
    by_name = {s.name: s for s in (*BUILTIN_PARAMS, *specs)}
    node.add_pre_set_parameters_callback(lambda params: [_typed(by_name.get(p.name), p) for p in params])
    node.add_on_set_parameters_callback(lambda params: _verdict(node, by_name, params)[0])
    return schema.from_checked(values) if isinstance(schema, type) else values


def _typed(spec: ParamSpec | None, p: Parameter) -> Parameter:
    """The set request in the schema's type where it converts exactly (an int for a double; text that rcl
    reads as numbers, as ros2cli sends "[1e9, 0.0]"); anything else unchanged, for the check to refuse."""
    if spec is None or spec.builtin:
        return p
    value = _plain(p.value)
    if isinstance(value, str) and spec.kind != "str":
        try:
            value = parse_value(value, f"parameter '{p.name}'")
        except ParamError:
            return p
    value = _as_kind(spec.kind, value)
    if value == [] and spec.kind in _ARRAY_TYPES:
        return Parameter(p.name, _ARRAY_TYPES[spec.kind], [])
    try:
        return Parameter(p.name, value=value)
    except (TypeError, ValueError):
        return p


def _as_kind(kind: str, value: Any) -> Any:
    def number(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    if kind == "float" and number(value):
        return float(value)
    if kind == "float[]" and isinstance(value, list) and all(number(v) for v in value):
        return [float(v) for v in value]
    return value


def _verdict(node: Node, by_name: Mapping[str, ParamSpec],
             params: Sequence[Parameter]) -> tuple[SetParametersResult, dict[str, Any]]:
    """Check a set request with the schema: (the result, {name: checked value} of the schema's parameters)."""
    where = f"{node.get_name()}."
    accepted: dict[str, Any] = {}
    for p in params:
        spec = by_name.get(p.name)
        if spec is None:
            continue
        try:
            accepted[p.name] = spec.check(_plain(p.value), where)
        except ParamError as exc:
            node.get_logger().warning(f"refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc)), {}
    return SetParametersResult(successful=True), accepted


def on_param_change(node: Node, specs: Sequence[ParamSpec] | type[ParamGroup],
                    apply: Callable[[dict[str, Any]], None]) -> None:
    """Hand accepted run-time changes to ``apply`` ({name: checked value}); a ValueError it raises refuses
    the change with its message (the old values stay)."""
    all_specs = specs.specs() if isinstance(specs, type) else tuple(specs)
    by_name = {s.name: s for s in all_specs if not s.builtin}

    def callback(params: list[Parameter]) -> SetParametersResult:
        result, accepted = _verdict(node, by_name, params)
        if not result.successful:
            return result
        try:
            apply(accepted)
        except ValueError as exc:
            node.get_logger().warning(f"refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)
