"""Node parameter schemas, and the one place their values are checked (no rclpy import).

A node's schema is a frozen dataclass of ``param(...)`` fields; nested groups give the dotted names
(``p.disturbance.constant`` is the ROS parameter ``disturbance.constant``). ``Schema.specs()`` lists
them as :class:`ParamSpec` (name, default, meaning, range or choices), which the nodes declare with
descriptors (``rrr3_ros.params``) and the offline runner validates against; ``Schema.from_values``
checks a mapping and returns the typed object. Every check happens here, once, on the way in: an
unknown name, a wrong type, a value out of range or not one of the choices, a list of the wrong
length or with a name twice, a file that does not exist: ``ParamError`` naming ``node.parameter``.

Types follow ROS: an integer is accepted where a double is meant (``kp: [30, 30, 30]``) and becomes
a double; a double is refused where an integer is meant; strings are never numbers. Parameter files
and command lines are read as rcl reads them (``rrr3_ros.rcl_params``), so ``1e9`` is a number here too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cache
from pathlib import Path
from typing import Any, ClassVar, Self, TypeVar

import yaml

from rrr3_model import checks
from rrr3_ros.rcl_params import Assignment, ParamError, file_assignments, parse_ros_args, resolve

ParamValue = bool | int | float | str | list[float] | list[int] | list[str]
TIMING_MODES = ("lockstep", "realtime")
# The loop runs at one period: each node's name for it, and the default of all three.
LOOP_PERIODS = {"plant_node": "control_period", "controller_node": "control_period",
                "trajectory_node": "publish_period"}
DEFAULT_PERIOD = 0.001
_SPEC = "rrr3_param"
_GROUP = "rrr3_group"


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default (its type is the parameter's type), meaning, limits.

    ``min``/``max`` bound a number or every element of a list; ``choices`` lists the allowed values
    (or element values); ``path`` is "read" (an existing file) or "write" (a file in an existing
    folder), the empty string meaning none; ``builtin`` marks a parameter rclpy declares itself
    (``use_sim_time``): checked, never declared.
    """

    name: str
    default: ParamValue
    description: str
    min: float | None = None
    max: float | None = None
    choices: tuple[Any, ...] = ()
    length: int | None = None  # required list length
    read_only: bool = True
    path: str | None = None
    builtin: bool = False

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
        if isinstance(d, list | tuple):
            if d and all(isinstance(v, str) for v in d):
                return "str[]"
            if d and all(isinstance(v, int) and not isinstance(v, bool) for v in d):
                return "int[]"
            return "float[]"
        raise TypeError(f"unsupported default for {self.name}: {d!r}")

    def check(self, value: Any, where: str = "") -> ParamValue:
        """The value converted to this parameter's type, or ParamError naming ``where + name``."""
        key = f"{where}{self.name}"
        kind = self.kind
        if not kind.endswith("[]"):
            return self._one(f"parameter '{key}'", value, kind)
        out = checks.items(f"parameter '{key}'", value, self.length, ParamError)
        checked = [self._one(f"parameter '{key}[{i}]'", v, kind[:-2]) for i, v in enumerate(out)]
        if kind == "str[]":
            checks.distinct(f"parameter '{key}'", checked, ParamError)
        return checked  # type: ignore[return-value]

    def _one(self, label: str, value: Any, kind: str) -> Any:
        if kind == "bool":
            v: Any = checks.flag(label, value, ParamError)
        elif kind == "str":
            v = checks.text(label, value, ParamError)
            if self.path:
                _check_path(label, v, self.path)
            if self.kind == "str[]" and not v:
                raise ParamError(f"{label} must not be empty")
        else:
            v = checks.number(label, value, integer=kind == "int", low=self.min, high=self.max, error=ParamError)
        if len(self.choices) == 1 and not (type(v) is type(self.choices[0]) and v == self.choices[0]):
            raise ParamError(f"{label} must be {_literal(self.choices[0])}, got {_literal(v)}: {self.description}")
        if self.choices:
            checks.one_of(label, v, self.choices, ParamError)
        return v


def _check_path(label: str, value: str, mode: str) -> None:
    if not value:
        return
    p = Path(value)
    if mode == "read" and not p.is_file():
        raise ParamError(f"{label}: file '{value}' does not exist")
    if mode == "write" and not p.absolute().parent.is_dir():
        raise ParamError(f"{label}: folder '{p.absolute().parent}' does not exist, so '{value}' cannot be written")


# rclpy declares these on every node; a schema may restrict one by listing its own builtin spec.
BUILTIN_PARAMS = (
    ParamSpec("use_sim_time", False, "take the time from /clock", builtin=True, read_only=False),
    ParamSpec("start_type_description_service", True, "serve the node's message type descriptions", builtin=True),
)


def validate_params(specs: Sequence[ParamSpec], values: Mapping[str, Any], node: str = "") -> dict[str, ParamValue]:
    """Defaults overlaid with ``values``, every value checked; unknown names refused; builtins checked only."""
    by_name = {s.name: s for s in (*BUILTIN_PARAMS, *specs)}
    where = f"{node}." if node else ""
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        known = ", ".join(sorted(s.name for s in specs if not s.builtin))
        raise ParamError(f"unknown parameter '{where}{unknown[0]}' (known: {known})")
    out: dict[str, ParamValue] = {s.name: s.default for s in specs if not s.builtin}
    for name, value in values.items():
        checked = by_name[name].check(value, where)
        if not by_name[name].builtin:
            out[name] = checked
    return out


# --- schemas as typed dataclasses --------------------------------------------------------------

def param(default: ParamValue, description: str, *, min: float | None = None, max: float | None = None,
          choices: Iterable[Any] = (), length: int | None = None, read_only: bool = True,
          path: str | None = None) -> Any:
    """A schema field: its default (lists as tuples) and, in its metadata, its ParamSpec."""
    spec = ParamSpec("", default, description, min, max, tuple(choices), length, read_only, path)
    return field(default=_frozen(default), metadata={_SPEC: spec})


def joint_names_param(order: str) -> Any:
    """A loop node's joint_names field: the actuated joints, in the order of its ``order`` arrays."""
    return param(["joint1", "joint2", "joint3"], f"actuated joints, in {order} order", length=3)


def timing_mode_param(lockstep: str, realtime: str) -> Any:
    """A loop node's timing_mode field; what the node does per step of the loop in each mode."""
    return param("lockstep", f"lockstep: {lockstep}; realtime: {realtime}", choices=TIMING_MODES)


def group(cls: type[ParamGroup], label: str = "") -> Any:
    """A schema field holding a nested group; its parameters are named ``<field>.<name>`` and their
    descriptions start with ``label``."""
    return field(default_factory=cls, metadata={_GROUP: label})


def _frozen(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


class ParamGroup(Mapping[str, Any]):
    """Base of the schema dataclasses: typed attributes (``p.sensors.seed``), and read access by ROS
    name (``p["sensors.seed"]``, ``dict(p)``) for code that still looks values up by name.

    ``BUILTINS``: builtin parameters this node restricts (e.g. ``use_sim_time`` must stay false).
    """

    BUILTINS: ClassVar[tuple[ParamSpec, ...]] = ()

    @classmethod
    def specs(cls) -> tuple[ParamSpec, ...]:
        return _specs(cls)

    @classmethod
    def from_values(cls, values: Mapping[str, Any], node: str = "") -> Self:
        """The typed parameters from a mapping of ROS names (defaults for the missing ones), checked."""
        return cls.from_checked(validate_params(cls.specs(), values, node))

    @classmethod
    def from_checked(cls, values: Mapping[str, Any], prefix: str = "") -> Self:
        """The typed parameters from already validated values (every name present): no check here."""
        kwargs = {}
        for f in fields(cls):  # type: ignore[arg-type]
            if _GROUP in f.metadata:
                kwargs[f.name] = f.default_factory.from_checked(values, f"{prefix}{f.name}.")  # type: ignore[misc,union-attr]
            else:
                kwargs[f.name] = _frozen(values[f"{prefix}{f.name}"])
        return cls(**kwargs)

    def flat(self) -> dict[str, ParamValue]:
        """{ROS name: value}, lists as lists (what a parameter file holds)."""
        return {name: list(v) if isinstance(v, tuple) else v for name, v in self.items()}

    def __getitem__(self, name: str) -> Any:
        head, _, rest = name.partition(".")
        if head not in {f.name for f in fields(self)}:  # type: ignore[arg-type]
            raise KeyError(name)
        value = getattr(self, head)
        return value[rest] if rest else value

    def __iter__(self) -> Iterator[str]:
        return (s.name for s in self.specs() if not s.builtin)

    def __len__(self) -> int:
        return sum(1 for _ in self)


G = TypeVar("G", bound=ParamGroup)


@cache
def _specs(cls: type[ParamGroup], prefix: str = "", label: str = "") -> tuple[ParamSpec, ...]:
    out: list[ParamSpec] = []
    for f in fields(cls):  # type: ignore[arg-type]
        if _GROUP in f.metadata:
            out += _specs(f.default_factory, f"{prefix}{f.name}.", label + f.metadata[_GROUP])  # type: ignore[arg-type]
        else:
            spec = f.metadata[_SPEC]
            out.append(replace(spec, name=f"{prefix}{f.name}", description=label + spec.description))
    return (*out, *(cls.BUILTINS if not prefix else ()))


# --- parameter files and command lines -------------------------------------------------------------

def read_param_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """{section ('plant_node', '/**', ...): {parameter: value}} of one ROS parameter file, typed as rcl types it."""
    out: dict[str, dict[str, Any]] = {}
    for a in file_assignments(path):
        out.setdefault(a.section, {})[a.name] = a.value
    return out


def _layers(paths: Iterable[str | Path]) -> list[Assignment]:
    return [a for path in paths for a in file_assignments(path)]


def load_param_files(paths: Iterable[str | Path], node: str) -> dict[str, Any]:
    """The raw values node ``node`` gets from layered files, as ``--params-file a --params-file b`` gives them.

    ParamError where rcl would silently give the node another value than the last file that sets it
    (a later file changing a value's type, an empty list over a value, '/**' after a node's own section).
    """
    return {name: a.value for name, a in resolve(_layers(paths), f"/{node}").items()}


def check_loop_periods(assignments: Sequence[Assignment]) -> None:
    """Refuse files that give the loop's nodes different periods (plant and controller control_period,
    trajectory publish_period; an unset one is the default). Only files with a section for one of these
    nodes are a loop's files; a value that is no number is left to that node's own check."""
    if not any(a.section.rsplit("/", 1)[-1] in LOOP_PERIODS for a in assignments):
        return
    periods: dict[str, float] = {}
    for node, key in LOOP_PERIODS.items():
        given = resolve(assignments, f"/{node}", only={key}).get(key)
        value = DEFAULT_PERIOD if given is None else given.value
        if isinstance(value, int | float) and not isinstance(value, bool):
            periods[f"{node}.{key}"] = float(value)
    if len(set(periods.values())) > 1:
        listed = ", ".join(f"'{k}' = {v:g}" for k, v in periods.items())
        raise ParamError(f"parameter files give the loop different periods: {listed} (one period for all three)")


def check_scenario_files(paths: Iterable[str | Path]) -> None:
    """The checks across nodes of a set of parameter files (the loop period), as each node makes at start-up."""
    check_loop_periods(_layers(paths))


def command_line_values(argv: Sequence[str], node: str, fqn: str | None = None) -> dict[str, Any]:
    """The raw values a node named ``node`` gets from its command line (``--ros-args`` with
    ``--params-file`` and ``-p``), with the refusals of :func:`load_param_files` and the loop-period check.
    ``fqn``: the node's fully qualified name, if known (else derived from the remaps)."""
    args = parse_ros_args(argv)
    values = {name: a.value for name, a in resolve(args.assignments, fqn or args.fully_qualified_name(node)).items()}
    if node in LOOP_PERIODS:
        check_loop_periods(args.assignments)
    return values


def validate_command_line(argv: Sequence[str], node: str, specs: Sequence[ParamSpec]) -> dict[str, ParamValue]:
    """What ``node`` started with ``argv`` would run with, checked: ParamError naming the parameter otherwise."""
    return validate_params(specs, command_line_values(argv, node), node)


def dump_param_file(nodes: Mapping[str, Mapping[str, ParamValue]]) -> str:
    """A ROS parameter file text for {node: {param: value}} (dotted names kept flat, which ROS accepts).

    Empty lists are left out: rcl cannot type `[]` and would hand the node no value; the node's
    default (also empty) applies instead.
    """
    def plain(v: Any) -> Any:
        return list(v) if isinstance(v, tuple) else v

    body = {n: {"ros__parameters": {k: plain(x) for k, x in v.items() if plain(x) != []}} for n, v in nodes.items()}
    return yaml.safe_dump(body, sort_keys=False)


# --- documentation ---------------------------------------------------------------------------------

def constraint_text(spec: ParamSpec) -> str:
    """The allowed values in words: the descriptor's additional_constraints and the README's table."""
    parts = []
    if spec.length is not None:
        parts.append(f"{spec.length} elements")
    if spec.choices:
        parts.append("one of: " + ", ".join(_literal(c) for c in spec.choices))
    if spec.min is not None or spec.max is not None:
        lo = "-inf" if spec.min is None else f"{spec.min:g}"
        hi = "inf" if spec.max is None else f"{spec.max:g}"
        parts.append(f"{'each in ' if spec.kind.endswith('[]') else ''}[{lo}, {hi}]")
    if spec.kind == "str[]":
        parts.append("distinct, non-empty")
    if spec.path == "read":
        parts.append("an existing file, or empty")
    if spec.path == "write":
        parts.append("a file in an existing folder, or empty")
    return "; ".join(parts)


def _literal(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float) and math.isfinite(v):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_literal(x) for x in v) + "]"
    return str(v) if v != "" else '""'


def markdown_table(node: str, specs: Sequence[ParamSpec]) -> str:
    """The README's table of one node's parameters: name, default, allowed values, meaning."""
    rows = [f"| `{s.name}` | `{_literal(s.default)}` | {constraint_text(s) or 'any'} | "
            f"{s.description}{'' if s.read_only else ' (settable at run time)'} |" for s in specs if not s.builtin]
    return "\n".join([f"**{node}**", "", "| parameter | default | allowed | meaning |", "|---|---|---|---|", *rows])
