"""Parameters as rcl reads them from a node's command line: files, ``-p`` rules, sections, layering (no rclpy).

rcl (rcl_yaml_param_parser, Jazzy) and rclpy do four things that PyYAML and a dict update do not:

* Scalars are typed by rcl's own rules: ``1e9``, ``nan`` and ``.inf`` are doubles, ``~``, ``null``,
  ``1_000`` and dates are strings, ``yes``/``on`` are true, ``0x10`` and ``010`` are integers (16, 8);
  quoted or ``!!str`` scalars are strings. A list must hold one type (``[1, 2.0]`` fails at start-up);
  an empty list sets no value.
* Every ``--params-file`` and ``-p name:=value`` (section ``/**``; ``node:name:=value`` for one node)
  writes into one table of sections, kept in the order each section name first appears. A section
  applies to a node when its name matches the node's fully qualified name (``plant_node`` and
  ``/plant_node`` exactly, ``/*`` one name, ``/**`` any); rclpy overlays the matching sections in
  that order, so a ``-p`` after a file whose node section was first does override it, but one written
  into a ``/**`` that appeared earlier does not.
* Within a section a value of another type does not replace the earlier one: both are kept, and the
  node gets the first in the order bool, integer, double, string, arrays (``control_period: "fast"``
  after ``0.001`` leaves 0.001; ``[30, 30, 30]`` after ``[30.0, 30.0, 30.0]`` gives the integers).
* An empty list leaves the earlier value in place.

:func:`resolve` gives what the node gets as the user meant it (the last assignment that applies) and
refuses every layering where rcl would silently hand the node something else, naming the parameter and
both places. The nodes and the offline runner use it, so that they accept the same files and see the
same values.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

RclValue = bool | int | float | str | list[bool] | list[int] | list[float] | list[str]
PARAMS_KEY = "ros__parameters"
ALL_NODES = "/**"
# rclpy takes the first value present in this order when one section holds several types.
TYPE_ORDER = ("bool", "integer", "double", "string", "bool array", "integer array", "double array", "string array")
_VALUE_FLAGS = {"-p", "--param", "-r", "--remap", "--params-file", "--log-level", "--log-file-name",
                "--log-config-file", "-e", "--enclave"}
_TRUE = {"Y", "y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
_FALSE = {"N", "n", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
_YAML_INF_NAN = {".nan": math.nan, ".NaN": math.nan, ".NAN": math.nan, **{
    f"{sign}{text}": (-math.inf if sign == "-" else math.inf)
    for sign in ("", "+", "-") for text in (".inf", ".Inf", ".INF")}}
# strtoll(value, &end, 0) over the whole text: hexadecimal, octal (leading 0) or decimal.
_INT = re.compile(r"[ \t\n\v\f\r]*([+-]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)")
# strtod over the whole text: decimal, hexadecimal, inf/infinity, nan/nan(...), any case.
_FLOAT = re.compile(r"[ \t\n\v\f\r]*[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:e[+-]?\d+)?|0x(?:[0-9a-f]+\.?[0-9a-f]*|\.[0-9a-f]+)"
                    r"(?:p[+-]?\d+)?|inf(?:inity)?|nan(?:\([0-9a-z_]*\))?)", re.IGNORECASE)
_RULE = re.compile(r"(?:(\w+):)?(\w+(?:\.\w+)*):=(.*)", re.DOTALL)
_REMAP = re.compile(r"(?:(\w+):)?(__node|__name|__ns):=(.+)", re.DOTALL)


class ParamError(ValueError):
    """A parameter file, rule or value is wrong; the message names the parameter (or the file)."""


@dataclass(frozen=True)
class Assignment:
    """One value written for one parameter in one section, and where (for messages)."""

    section: str  # node-name pattern as written: "/**", "plant_node", "/**/plant_node"
    name: str  # parameter name, nested keys joined by dots
    value: RclValue  # as rcl types it; [] = no value
    origin: str  # "file 'a.yaml'" or "-p kp:=[1, 2, 3]"


def rcl_type(value: RclValue) -> str | None:
    """rcl's type of a value (see TYPE_ORDER); None for an empty list (rcl: no value)."""
    if isinstance(value, list):
        return None if not value else f"{rcl_type(value[0])} array"
    return {bool: "bool", int: "integer", float: "double", str: "string"}[type(value)]


def scalar(text: str, quoted: bool = False) -> bool | int | float | str:
    """A YAML scalar's value as rcl_yaml_param_parser's get_value types it (quoted: always a string)."""
    if quoted:
        return text
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    m = _INT.fullmatch(text)
    if m:
        digits = m.group(2)
        base = 16 if digits[:2] in ("0x", "0X") else 8 if len(digits) > 1 and digits[0] == "0" else 10
        v = int(digits, base) * (-1 if m.group(1) == "-" else 1)
        if -(2**63) <= v < 2**63:
            return v  # else strtoll overflows (ERANGE) and strtod gets its turn
    if text in _YAML_INF_NAN:
        return _YAML_INF_NAN[text]
    v = _strtod(text)
    return text if v is None else v


def _strtod(text: str) -> float | None:
    """strtod over the whole text, or None: not a number, or out of range (ERANGE: rcl keeps the text)."""
    if not _FLOAT.fullmatch(text):
        return None
    body = text.strip()
    bare = body.lstrip("+-").lower()
    if bare.startswith("nan"):
        return math.nan
    if bare.startswith("inf"):
        return -math.inf if body.startswith("-") else math.inf
    hexa = bare.startswith("0x")
    try:
        v = float.fromhex(body) if hexa else float(body)
    except OverflowError:
        return None
    mantissa = re.split("p" if hexa else "e", bare[2:] if hexa else bare)[0]
    if math.isinf(v) or (abs(v) < sys.float_info.min and any(c not in "0." for c in mantissa)):
        return None
    return v


class _Loader(yaml.SafeLoader):
    """Composes the node tree only: an untagged scalar keeps its text, to be typed by rcl's rules."""

    def resolve(self, kind: Any, value: Any, implicit: Any) -> Any:
        return _UNTAGGED if kind is yaml.ScalarNode else super().resolve(kind, value, implicit)


_UNTAGGED = "rrr3:untagged"
_STR_TAG = "tag:yaml.org,2002:str"


def _compose(text: str) -> yaml.Node | None:
    return yaml.compose(text, Loader=_Loader)


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def _value(node: yaml.Node, label: str, seen: set[int]) -> RclValue:
    """A parameter's value from its YAML node: a scalar or a list of scalars of one type."""
    if id(node) in seen:
        raise ParamError(f"{label} reuses an anchor (*alias): rcl does not support aliases")
    seen.add(id(node))
    if isinstance(node, yaml.ScalarNode):
        quoted = node.style in ("'", '"') or node.tag == _STR_TAG
        if node.value == "" and not quoted:
            raise ParamError(f"{label} has no value")
        return scalar(node.value, quoted)
    if isinstance(node, yaml.SequenceNode):
        if not all(isinstance(item, yaml.ScalarNode) for item in node.value):
            raise ParamError(f"{label} holds a list or mapping inside a list: rcl takes lists of plain values only")
        values = [_value(item, f"{label}[{i}]", seen) for i, item in enumerate(node.value)]
        kinds = {rcl_type(v) for v in values}
        if len(kinds) > 1:
            hint = " (write 30.0, not 30, in a list of doubles)" if kinds == {"integer", "double"} else ""
            raise ParamError(f"{label} mixes {' and '.join(sorted(f'{k}s' for k in kinds if k))} in one list "
                             f"{values!r}: rcl refuses such a list{hint}")
        return values  # type: ignore[return-value]
    raise ParamError(f"{label} must be a value or a list of values")


def _params(node: yaml.Node, section: str, prefix: str, origin: str, seen: set[int]) -> list[Assignment]:
    if not isinstance(node, yaml.MappingNode):
        raise ParamError(f"{origin}: '{section}.{PARAMS_KEY}' must be a mapping of parameter names")
    out: list[Assignment] = []
    for key, value in node.value:
        if not isinstance(key, yaml.ScalarNode) or key.value == "":
            raise ParamError(f"{origin}: '{section}.{PARAMS_KEY}' has a key that is not a name")
        name = prefix + key.value
        if isinstance(value, yaml.MappingNode):
            out += _params(value, section, f"{name}.", origin, seen)
        else:
            out.append(Assignment(section, name, _value(value, f"{origin}: parameter '{section}.{name}'", seen),
                                  origin))
    return out


def _sections(node: yaml.Node, names: list[str], origin: str, seen: set[int]) -> list[Assignment]:
    """Node-name keys nest (`/**: plant_node: ros__parameters:` is section '/**/plant_node') down to
    exactly one key 'ros__parameters'."""
    if not names and not isinstance(node, yaml.MappingNode):
        raise ParamError(f"{origin} must map node names to '{PARAMS_KEY}'")
    if not names and not node.value:
        return []  # {}: no node at all
    where = f"node '{'/'.join(names)}'" if names else "the file"
    if not isinstance(node, yaml.MappingNode) or not node.value:
        raise ParamError(f"{origin}: {where} must contain exactly one key '{PARAMS_KEY}' (or nested node names)")
    keys = [k.value if isinstance(k, yaml.ScalarNode) else None for k, _ in node.value]
    if PARAMS_KEY in keys:
        if len(keys) != 1 or not names:
            raise ParamError(f"{origin}: {where} must contain exactly one key '{PARAMS_KEY}', after a node name")
        return _params(node.value[0][1], "/".join(names), "", origin, seen)
    out: list[Assignment] = []
    for key, (_, value) in zip(keys, node.value, strict=True):
        if not key:
            raise ParamError(f"{origin}: node names must be plain text, got {key!r}")
        out += _sections(value, [*names, key], origin, seen)
    return out


def file_assignments(path: str | Path) -> list[Assignment]:
    """Every assignment in one ROS parameter file, in file order; ParamError naming the file otherwise."""
    p = Path(path)
    origin = f"parameter file '{p}'"
    if not p.is_file():
        raise ParamError(f"{origin} does not exist")
    try:
        text = p.read_text()
    except UnicodeDecodeError:
        raise ParamError(f"{origin} is not a text file") from None
    except OSError as exc:
        raise ParamError(f"{origin} cannot be read: {exc.strerror}") from None
    try:
        root = _compose(text)
    except yaml.YAMLError as exc:
        raise ParamError(f"{origin} is not valid YAML: {_one_line(exc)}") from None
    return [] if root is None else _sections(root, [], origin, set())


def parse_value(text: str, label: str) -> RclValue:
    """The value of a ``-p name:=value`` rule (or a string set at run time) as rcl parses it."""
    try:
        node = _compose(text)
    except yaml.YAMLError as exc:
        raise ParamError(f"{label}: {text!r} is not a valid YAML value ({_one_line(exc)})") from None
    if node is None or isinstance(node, yaml.MappingNode):
        raise ParamError(f"{label}: {text!r} is not a value or a list of values")
    return _value(node, label, set())


def rule_assignment(rule: str) -> Assignment:
    """``name:=value`` (section /**) or ``node:name:=value`` from ``-p``."""
    m = _RULE.fullmatch(rule)
    if not m:
        raise ParamError(f"'-p {rule}' is not a parameter rule name:=value")
    node, name, text = m.groups()
    section = node or ALL_NODES
    return Assignment(section, name, parse_value(text, f"parameter '{name}' in -p {rule}"), f"-p {rule}")


@dataclass(frozen=True)
class RosArgs:
    """What a command line's ``--ros-args`` sections say about parameters and the node's name."""

    assignments: tuple[Assignment, ...]
    remaps: tuple[str, ...]

    def fully_qualified_name(self, node_name: str) -> str:
        """The node's name after the first matching ``__node`` (``__name``) and ``__ns`` remaps."""
        name = self._remapped(node_name, ("__node", "__name")) or node_name
        ns = (self._remapped(node_name, ("__ns",)) or "").strip("/")
        return f"/{ns}/{name}" if ns else f"/{name}"

    def _remapped(self, node_name: str, keys: tuple[str, ...]) -> str | None:
        for rule in self.remaps:
            m = _REMAP.fullmatch(rule)
            if m and m.group(2) in keys and m.group(1) in (None, node_name):
                return m.group(3)
        return None


def parse_ros_args(argv: Sequence[str]) -> RosArgs:
    """The parameter layers (``--params-file``, ``-p``/``--param``, in order) and remaps of a command line."""
    assignments: list[Assignment] = []
    remaps: list[str] = []
    inside = False
    i = 0
    while i < len(argv):
        arg = argv[i]
        i += 1
        if arg == "--ros-args":
            inside = True
        elif not inside:
            continue
        elif arg == "--":
            inside = False
        elif arg in _VALUE_FLAGS:
            if i >= len(argv):
                raise ParamError(f"'{arg}' ends the command line without its value")
            value = argv[i]
            i += 1
            if arg == "--params-file":
                assignments += file_assignments(value)
            elif arg in ("-p", "--param"):
                assignments.append(rule_assignment(value))
            elif arg in ("-r", "--remap"):
                remaps.append(value)
    return RosArgs(tuple(assignments), tuple(remaps))


def section_matches(section: str, fqn: str) -> bool:
    """rclpy's test: the section name, with a leading '/', as a regex ('/*' one name, '/**' any) on the FQN."""
    name = section if section.startswith("/") else f"/{section}"
    return re.fullmatch(name.replace("/*", r"(/\w+)"), fqn) is not None


def _same(a: RclValue, b: RclValue) -> bool:
    """The same value of the same rcl type (NaN is NaN)."""
    xs, ys = (a, b) if isinstance(a, list) and isinstance(b, list) else ([a], [b])
    return rcl_type(a) == rcl_type(b) and len(xs) == len(ys) and all(
        x == y or (x != x and y != y) for x, y in zip(xs, ys, strict=True))


def _why(got: Assignment, want: Assignment) -> str:
    if got.section != want.section:
        return (f"rcl applies sections in the order their names first appear, so '{got.section}' overrides "
                f"'{want.section}'")
    if want.value == []:
        return "an empty list does not replace an earlier value"
    return f"a layer cannot change the type ({rcl_type(got.value)} there, {rcl_type(want.value)} here)"


def resolve(assignments: Iterable[Assignment], fqn: str, only: set[str] | None = None) -> dict[str, Assignment]:
    """The assignment that gives each parameter of node ``fqn`` its value: the last one that applies.

    ParamError where rcl would hand the node another value (see the module docstring). ``only``
    restricts the result (and the refusals) to these parameter names.
    """
    table: dict[str, dict[str, dict[str | None, Assignment]]] = {}
    last: dict[str, Assignment] = {}
    for a in assignments:
        if only is not None and a.name not in only:
            continue
        variant = table.setdefault(a.section, {}).setdefault(a.name, {})
        if a.value != []:
            variant[rcl_type(a.value)] = a
        if section_matches(a.section, fqn):
            last[a.name] = a
    got: dict[str, Assignment | None] = {}
    for section, params in table.items():
        if section_matches(section, fqn):
            for name, variant in params.items():
                got[name] = next((variant[t] for t in TYPE_ORDER if t in variant), None)
    node = fqn.rsplit("/", 1)[-1]
    for name, want in last.items():
        have = got[name]
        if have is want or (have is None and want.value == []) or (have is not None and _same(have.value, want.value)):
            continue
        if have is None:  # a later section's empty list takes the value away
            raise ParamError(f"parameter '{node}.{name}': {want.origin} sets {want.value!r}, but an empty list "
                             "in a section applied after it leaves the node no value")
        raise ParamError(f"parameter '{node}.{name}': {want.origin} sets {want.value!r}, but rcl would silently "
                         f"keep {have.value!r} from {have.origin}: {_why(have, want)}; set it in one place, or "
                         "with the same type in every layer")
    return last
