"""rcl_params reads parameter files and command lines as rcl does: scalar typing, sections, layering.

The layering test is differential: random layered files and -p rules go both through `resolve` and
through rclpy itself (a node's own command line, in-process on a private domain); where resolve accepts
a layering the node gets exactly its values, and where it refuses one rcl really hands the node
something other than the last value written.
"""

from __future__ import annotations

import copy
import math
import random
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rrr3_ros.launch import isolated_env
from rrr3_ros.rcl_params import (
    ParamError,
    file_assignments,
    parse_ros_args,
    parse_value,
    resolve,
    rule_assignment,
    scalar,
    section_matches,
)

# text -> what rcl makes of it (checked against rclpy in test_scalars_type_as_in_rclpy)
SCALARS = {
    "1e9": 1e9, "nan": math.nan, ".nan": math.nan, "~": "~", "null": "null", "on": True, "Yes": True, "n": False,
    "off": False, "0x10": 16, "010": 8, "08": 8.0, "1_000": "1_000", "+1": 1, "-.5": -0.5, "inf": math.inf,
    "-.inf": -math.inf, "1.": 1.0, "1e-3": 1e-3, "2019-01-01": "2019-01-01", "1e400": "1e400", "0x1p3": 8.0,
    "99999999999999999999": 1e20, "Infinity": math.inf, "+.nan": "+.nan", "0x": "0x", "abc": "abc", "-7": -7,
}


def same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def equal(a: object, b: object) -> bool:
    """The same ROS value: same types, NaN equals NaN, an empty list equals no value."""
    if a in ([], None) or b in ([], None):
        return a in ([], None) and b in ([], None)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return same(a, b)


def literal(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(literal(x) for x in v) + "]"
    return str(v)


@pytest.fixture(scope="module")
def context():
    """An rclpy context on a private domain: nodes created in it only parse their own command line."""
    env = isolated_env()
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    yield ctx
    rclpy.shutdown(context=ctx)


def rclpy_overrides(context: Context, argv: list[str], name: str = "plant_node") -> dict[str, object] | str:
    """What rclpy gives node `name` for its own command line argv, or the error text of rcl."""
    try:
        node = Node(name, context=context, cli_args=argv, use_global_arguments=False,
                    start_parameter_services=False, enable_rosout=False)
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"
    try:
        return {k: None if p.type_ == Parameter.Type.NOT_SET else
                list(p.value) if isinstance(p.value, list | tuple) else p.value
                for k, p in node._parameter_overrides.items()}
    finally:
        node.destroy_node()


def test_scalars_type_as_in_rclpy(context, tmp_path):
    for text, want in SCALARS.items():
        assert same(scalar(text), want), text
    f = tmp_path / "s.yaml"
    f.write_text("plant_node:\n  ros__parameters:\n" + "".join(f"    p{i}: {t}\n" for i, t in enumerate(SCALARS)))
    got = rclpy_overrides(context, ["--ros-args", "--params-file", str(f)])
    for i, (text, want) in enumerate(SCALARS.items()):
        assert same(got[f"p{i}"], want), (text, got[f"p{i}"])
    assert scalar("1.0", quoted=True) == "1.0"


def test_file_forms(tmp_path):
    f = tmp_path / "f.yaml"
    f.write_text("/**:\n  plant_node:\n    ros__parameters:\n      a: 1\nplant_node:\n  ros__parameters:\n"
                 "    nested:\n      b: [1.5, 2.5]\n    s: !!str 12\n    q: '1.0'\n    e: []\n")
    got = [(a.section, a.name, a.value) for a in file_assignments(f)]
    assert got == [("/**/plant_node", "a", 1), ("plant_node", "nested.b", [1.5, 2.5]), ("plant_node", "s", "12"),
                   ("plant_node", "q", "1.0"), ("plant_node", "e", [])]
    (tmp_path / "empty.yaml").write_text("")
    assert file_assignments(tmp_path / "empty.yaml") == []


@pytest.mark.parametrize(("text", "match"), [
    ("plant_node:\n  ros__parameters:\n    m: [1, 2.0]\n", r"'plant_node.m' mixes doubles and integers .*\(write 30.0"),
    ("plant_node:\n  ros__parameters:\n    m: [a, 1]\n", r"'plant_node.m' mixes integers and strings"),
    ("plant_node:\n  ros__parameters:\n    m: [[1], [2]]\n", r"'plant_node.m' holds a list or mapping inside a list"),
    ("plant_node:\n  ros__parameters:\n    m:\n", r"'plant_node.m' has no value"),
    ("plant_node:\n  ros__parameters:\n    a: &x 1\n    b: *x\n", r"'plant_node.b' reuses an anchor"),
    ("- 1\n", "must map node names to 'ros__parameters'"),
    ("plant_node:\n  parameters: {}\n", r"node 'plant_node/parameters' must contain exactly one key"),
    ("plant_node:\n  ros__parameters:\n    a: 1\n  other:\n    ros__parameters:\n      b: 2\n",
     r"node 'plant_node' must contain exactly one key 'ros__parameters'"),
    ("ros__parameters:\n  a: 1\n", "exactly one key 'ros__parameters', after a node name"),
    ("plant_node:\n  ros__parameters: 5\n", r"'plant_node.ros__parameters' must be a mapping"),
    ("plant_node: [\n", "is not valid YAML"),
])
def test_bad_files_are_refused_naming_the_parameter(tmp_path, text, match):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ParamError, match=match):
        file_assignments(f)


def test_unreadable_files_are_named(tmp_path):
    with pytest.raises(ParamError, match=r"parameter file .*nope\.yaml' does not exist"):
        file_assignments(tmp_path / "nope.yaml")
    (tmp_path / "bin.yaml").write_bytes(bytes(range(256)))
    with pytest.raises(ParamError, match=r"bin\.yaml' is not a text file"):
        file_assignments(tmp_path / "bin.yaml")


def test_rules_and_remaps():
    a = rule_assignment("kp:=[30, 30, 30]")
    assert (a.section, a.name, a.value) == ("/**", "kp", [30, 30, 30])
    b = rule_assignment("plant_node:sensors.seed:=7")
    assert (b.section, b.name, b.value) == ("plant_node", "sensors.seed", 7)
    assert parse_value("[1e9, 0.0, 0.0]", "kp") == [1e9, 0.0, 0.0]
    with pytest.raises(ParamError, match=r"parameter 'k' in -p k:=\[1, 2.0\] mixes"):
        rule_assignment("k:=[1, 2.0]")
    with pytest.raises(ParamError, match="is not a parameter rule"):
        rule_assignment("kp=3")
    args = parse_ros_args(["prog", "--ros-args", "-r", "__node:=renamed", "-r", "__ns:=/robot", "-p", "a:=1", "--",
                           "--other", "-p", "ignored:=1", "--ros-args", "--log-level", "debug", "--param", "b:=x"])
    assert [(x.name, x.value) for x in args.assignments] == [("a", 1), ("b", "x")]
    assert args.fully_qualified_name("plant_node") == "/robot/renamed"
    assert parse_ros_args(["--ros-args", "-r", "other:__node:=x"]).fully_qualified_name("plant_node") == "/plant_node"
    with pytest.raises(ParamError, match="'-p' ends the command line"):
        parse_ros_args(["--ros-args", "-p"])


@pytest.mark.parametrize(("section", "fqn", "match"), [
    ("/**", "/plant_node", True), ("plant_node", "/plant_node", True), ("/plant_node", "/plant_node", True),
    ("/*", "/plant_node", True), ("/**/plant_node", "/plant_node", True), ("/**/plant_node", "/a/b/plant_node", True),
    ("/*", "/ns/plant_node", False), ("/ns/plant_node", "/plant_node", False), ("plant", "/plant_node", False),
])
def test_section_matching(section, fqn, match):
    assert section_matches(section, fqn) is match


SECTIONS = ("/**", "plant_node", "/plant_node", "/**/plant_node", "other_node")
VALUES = (1, 2, 1.5, 0.001, "fast", True, [30, 30], [30.0, 31.0], ["a", "b"], [])


def random_case(rng: random.Random, folder: Path, k: int) -> list[str]:
    argv = ["--ros-args"]
    for i in range(rng.randint(1, 4)):
        if rng.random() < 0.3:
            name, value = rng.choice("abc"), rng.choice(VALUES)
            if value == []:
                continue  # rcl refuses an empty -p value
            node = rng.choice(("", "plant_node:"))
            argv += ["-p", f"{node}{name}:={literal(value)}"]
            continue
        body = {}
        for _ in range(rng.randint(1, 3)):
            value = copy.copy(rng.choice(VALUES))  # a shared list would be dumped as a YAML alias
            body.setdefault(rng.choice(SECTIONS), {"ros__parameters": {}})["ros__parameters"][rng.choice("abc")] = value
        path = folder / f"case{k}_{i}.yaml"
        path.write_text(yaml.safe_dump(body, default_flow_style=None))
        argv += ["--params-file", str(path)]
    return argv


def last_written(argv: list[str]) -> dict[str, object]:
    """The intended merge, by hand: every assignment that applies, in command-line order, the last one wins."""
    out: dict[str, object] = {}
    for a in parse_ros_args(argv).assignments:
        if section_matches(a.section, "/plant_node"):
            out[a.name] = a.value
    return out


def test_resolve_agrees_with_rclpy_or_refuses_what_rcl_gets_wrong(context, tmp_path):
    rng = random.Random(20261216)
    accepted = refused = 0
    for k in range(400):
        argv = random_case(rng, tmp_path, k)
        rcl = rclpy_overrides(context, argv)
        assert not isinstance(rcl, str), (argv, rcl)
        want = last_written(argv)
        try:
            got = {n: a.value for n, a in resolve(parse_ros_args(argv).assignments, "/plant_node").items()}
        except ParamError as exc:
            refused += 1
            assert any(not equal(rcl.get(n), v) for n, v in want.items()), (argv, str(exc), rcl, want)
            continue
        accepted += 1
        assert got == want
        assert all(equal(rcl.get(n), v) for n, v in got.items()), (argv, rcl, got)
        assert set(rcl) == set(got), (argv, rcl, got)
    print(f"{accepted} layerings accepted and equal to rclpy, {refused} refused where rclpy differs")
    assert accepted > 100 and refused > 50, (accepted, refused)
