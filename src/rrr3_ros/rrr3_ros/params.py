"""Declare a node's `ParamSpec`s as ROS parameters (descriptors with ranges) and read them back validated."""

from __future__ import annotations

import array
from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from rrr3_ros.param_spec import ParamError, ParamSpec, ParamValue

# Parameters every rclpy node may receive without declaring them itself.
_BUILTIN = {"use_sim_time", "start_type_description_service"}


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    text = spec.description
    if spec.choices:
        text += f" (one of: {', '.join(spec.choices)})"
    d = ParameterDescriptor(description=text, read_only=spec.read_only, dynamic_typing=True)
    if spec.min is not None or spec.max is not None:
        lo = spec.min if spec.min is not None else -1e300
        hi = spec.max if spec.max is not None else 1e300
        d.additional_constraints = f"range [{lo}, {hi}]"
        if spec.kind in ("int", "int[]"):
            d.integer_range = [IntegerRange(from_value=int(max(lo, -(2**62))), to_value=int(min(hi, 2**62)), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def declare_params(node: Node, specs: Sequence[ParamSpec]) -> dict[str, ParamValue]:
    """Declare every spec, refuse unknown overrides, and return the validated values (ParamError naming the key).

    Ranges are checked here by the spec (dynamic typing on), so an int written where a float is meant
    (`kp: [30, 30, 30]`) is accepted as ROS users expect, and every refusal names the node and parameter.
    """
    where = f"{node.get_name()}."
    overrides = dict(getattr(node, "_parameter_overrides", {}))
    known = {s.name for s in specs} | _BUILTIN
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ParamError(f"unknown parameter '{where}{unknown[0]}' (known: {', '.join(sorted(known - _BUILTIN))})")
    values: dict[str, ParamValue] = {}
    for spec in specs:
        p = node.declare_parameter(spec.name, spec.default, _descriptor(spec))
        value = list(p.value) if isinstance(p.value, array.array) else p.value
        values[spec.name] = spec.check(value, where)
    return values


def on_param_change(node: Node, specs: Sequence[ParamSpec], apply: Callable[[dict[str, Any]], None]) -> None:
    """Validate run-time parameter changes with the specs; `apply` receives the accepted {name: value}."""
    by_name = {s.name: s for s in specs}
    where = f"{node.get_name()}."

    def callback(params: list[Parameter]) -> SetParametersResult:
        accepted: dict[str, Any] = {}
        for p in params:
            spec = by_name.get(p.name)
            if spec is None:
                continue
            value = list(p.value) if isinstance(p.value, array.array) else p.value  # rclpy arrays
            try:
                accepted[p.name] = spec.check(value, where)
            except ParamError as exc:
                node.get_logger().warning(f"refused: {exc}")
                return SetParametersResult(successful=False, reason=str(exc))
        try:
            apply(accepted)
        except ValueError as exc:
            node.get_logger().warning(f"refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(callback)
