"""Node parameter schemas as data, shared by the ROS nodes and the offline runner (no rclpy import).

A node's parameters are a tuple of `ParamSpec`; `validate_params` checks a plain mapping against it
(unknown key, wrong type, out of range or not one of the choices: `ParamError` naming the key), and
`load_param_files` reads ROS parameter files (`node: ros__parameters: ...`, `/**` wildcards) the way
`--ros-args --params-file a.yaml --params-file b.yaml` layers them. `rrr3_ros.params` declares the
same specs on a node with descriptors and ranges.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

ParamValue = bool | int | float | str | list[float] | list[int] | list[str]


class ParamError(ValueError):
    """A parameter file or value is wrong; the message names the key."""


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default (its type is the parameter's type), meaning, limits."""

    name: str
    default: ParamValue
    description: str
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] = ()
    length: int | None = None  # required array length
    read_only: bool = True

    @property
    def kind(self) -> str:
        d = self.default
        if isinstance(d, bool):
            return "bool"
        if isinstance(d, int):
            return "int"
        if isinstance(d, float):
            return "float"
        if isinstance(d, str):
            return "str"
        if isinstance(d, list):
            if all(isinstance(v, str) for v in d) and d:
                return "str[]"
            if all(isinstance(v, int) and not isinstance(v, bool) for v in d) and d:
                return "int[]"
            return "float[]"
        raise TypeError(f"unsupported default for {self.name}: {d!r}")

    def check(self, value: Any, where: str = "") -> ParamValue:
        """The value converted to this parameter's type, or ParamError naming the key."""
        key = f"{where}{self.name}"
        kind = self.kind
        if kind == "bool":
            if not isinstance(value, bool):
                raise ParamError(f"parameter '{key}' must be a bool, got {value!r}")
            return value
        if kind in ("int", "float"):
            v = _scalar(key, value, kind)
            self._range(key, v)
            return v
        if kind == "str":
            if not isinstance(value, str):
                raise ParamError(f"parameter '{key}' must be a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ParamError(f"parameter '{key}' must be one of {list(self.choices)}, got {value!r}")
            return value
        if not isinstance(value, (list, tuple)):
            raise ParamError(f"parameter '{key}' must be a list, got {value!r}")
        if self.length is not None and len(value) != self.length:
            raise ParamError(f"parameter '{key}' must have {self.length} elements, got {len(value)}")
        if kind == "str[]":
            if not all(isinstance(v, str) for v in value):
                raise ParamError(f"parameter '{key}' must be a list of strings, got {value!r}")
            return list(value)
        elem = "int" if kind == "int[]" else "float"
        out = [_scalar(f"{key}[{i}]", v, elem) for i, v in enumerate(value)]
        for i, v in enumerate(out):
            self._range(f"{key}[{i}]", v)
        return out  # type: ignore[return-value]

    def _range(self, key: str, v: float) -> None:
        if self.min is not None and v < self.min:
            raise ParamError(f"parameter '{key}' = {v} is below its minimum {self.min}")
        if self.max is not None and v > self.max:
            raise ParamError(f"parameter '{key}' = {v} is above its maximum {self.max}")


def _scalar(key: str, value: Any, kind: str) -> int | float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"parameter '{key}' must be a{'n integer' if kind == 'int' else ' number'}, got {value!r}")
    if kind == "int":
        if not isinstance(value, int):
            raise ParamError(f"parameter '{key}' must be an integer, got {value!r}")
        return value
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(f"parameter '{key}' must be finite, got {value!r}")
    return v


def validate_params(specs: Sequence[ParamSpec], values: Mapping[str, Any], node: str = "") -> dict[str, ParamValue]:
    """Defaults overlaid with `values`, every value checked; unknown keys refused."""
    by_name = {s.name: s for s in specs}
    where = f"{node}." if node else ""
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ParamError(f"unknown parameter '{where}{unknown[0]}' (known: {', '.join(sorted(by_name))})")
    out: dict[str, ParamValue] = {s.name: s.default for s in specs}
    for k, v in values.items():
        out[k] = by_name[k].check(v, where)
    return out


def _flatten(prefix: str, tree: Mapping[str, Any], out: dict[str, Any]) -> None:
    """ROS parameter files nest dotted names: {a: {b: 1}} is parameter 'a.b'."""
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            _flatten(f"{name}.", v, out)
        else:
            out[name] = v


def read_param_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """{node name or '/**': {param: value}} from one ROS parameter file, with clear errors."""
    p = Path(path)
    if not p.is_file():
        raise ParamError(f"parameter file '{p}' does not exist")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise ParamError(f"parameter file '{p}' is not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ParamError(f"parameter file '{p}' must map node names to 'ros__parameters'")
    out: dict[str, dict[str, Any]] = {}
    for node, body in data.items():
        if not isinstance(body, Mapping) or set(body) != {"ros__parameters"}:
            raise ParamError(f"parameter file '{p}': node '{node}' must contain exactly one key 'ros__parameters'")
        params = body["ros__parameters"]
        if not isinstance(params, Mapping):
            raise ParamError(f"parameter file '{p}': '{node}.ros__parameters' must be a mapping")
        flat: dict[str, Any] = {}
        _flatten("", params, flat)
        out[str(node).lstrip("/") if node != "/**" else "/**"] = flat
    return out


def load_param_files(paths: Iterable[str | Path], node: str) -> dict[str, Any]:
    """The raw values one node gets from layered parameter files (later files win, '/**' applies to all)."""
    merged: dict[str, Any] = {}
    for path in paths:
        data = read_param_file(path)
        merged.update(data.get("/**", {}))
        merged.update(data.get(node, {}))
    return merged


def dump_param_file(nodes: Mapping[str, Mapping[str, ParamValue]]) -> str:
    """A ROS parameter file text for {node: {param: value}} (dotted names kept flat, which ROS accepts).

    Empty lists are left out: rcl cannot type `[]` and would hand the node no value; the node's
    default (also empty) applies instead.
    """
    body = {n: {"ros__parameters": {k: x for k, x in v.items() if x != []}} for n, v in nodes.items()}
    return yaml.safe_dump(body, sort_keys=False)
