"""The schema machinery: typed groups from dataclasses, the checks of every kind, builtins, files and
command lines layered as rcl layers them, the loop-period check, and the generated table."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass

import pytest
import yaml
from rrr3_ros.param_spec import (
    ParamError,
    ParamGroup,
    ParamSpec,
    check_scenario_files,
    command_line_values,
    constraint_text,
    dump_param_file,
    group,
    load_param_files,
    markdown_table,
    param,
    read_param_file,
    validate_command_line,
    validate_params,
)


@dataclass(frozen=True)
class Inner(ParamGroup):
    gain: float = param(1.0, "a gain", min=0.0, max=10.0)
    signs: tuple[int, ...] = param([1, -1], "two signs", length=2, choices=(-1, 1))


@dataclass(frozen=True)
class Toy(ParamGroup):
    BUILTINS = (ParamSpec("use_sim_time", False, "owns the clock", choices=(False,), builtin=True),)

    names: tuple[str, ...] = param(["a", "b"], "names", length=2)
    mode: str = param("x", "a mode", choices=("x", "z"), read_only=False)
    count: int = param(3, "a count", min=0, max=100)
    out: str = param("", "a file to write", path="write")
    inner: Inner = group(Inner, "inner: ")
    flags: tuple[float, ...] = param([], "any number of values", min=-1.0, max=1.0)


def test_specs_are_flat_with_dotted_names_and_labelled_descriptions():
    specs = Toy.specs()
    assert [s.name for s in specs] == ["names", "mode", "count", "out", "inner.gain", "inner.signs", "flags",
                                       "use_sim_time"]
    assert specs[4].description == "inner: a gain" and specs[-1].builtin
    assert {s.kind for s in specs} == {"str[]", "str", "int", "float", "int[]", "float[]", "bool"}


def test_typed_object_reads_by_attribute_and_by_name():
    p = Toy.from_values({"inner.gain": 2, "names": ["u", "v"], "flags": [0.5]})
    assert p.inner.gain == 2.0 and type(p.inner.gain) is float
    assert p.names == ("u", "v") and p["inner.gain"] == 2.0 and p["inner"] is p.inner
    assert dict(p)["count"] == 3 and "use_sim_time" not in p and len(p) == 7
    assert p.flat() == {"names": ["u", "v"], "mode": "x", "count": 3, "out": "", "inner.gain": 2.0,
                        "inner.signs": [1, -1], "flags": [0.5]}
    assert Toy.from_checked(p.flat()) == p
    with pytest.raises(FrozenInstanceError):
        p.count = 4  # type: ignore[misc]


CASES = [
    ({"nmes": ["a", "b"]}, r"unknown parameter 'toy.nmes' \(known: count, flags, inner.gain"),
    ({"names": ["a", "a"]}, r"'toy.names' lists 'a' twice"),
    ({"names": ["a", ""]}, r"'toy.names\[1\]' must not be empty"),
    ({"names": "a b"}, r"'toy.names' must be a list"),
    ({"mode": "w"}, r"'toy.mode' must be one of \['x', 'z'\], got 'w'"),
    ({"mode": 1}, r"'toy.mode' must be a string, got 1"),
    ({"count": 2.0}, r"'toy.count' must be an integer, got 2.0"),
    ({"count": True}, r"'toy.count' must be an integer, got True"),
    ({"count": 101}, r"'toy.count' = 101 is above its maximum 100"),
    ({"inner.gain": "1"}, r"'toy.inner.gain' must be a number, got '1'"),
    ({"inner.gain": float("nan")}, r"'toy.inner.gain' must be finite"),
    ({"inner.signs": [1, 0]}, r"'toy.inner.signs\[1\]' must be one of \[-1, 1\], got 0"),
    ({"inner.signs": [True, 1]}, r"'toy.inner.signs\[0\]' must be an integer"),
    ({"flags": [2.0]}, r"'toy.flags\[0\]' = 2.0 is above its maximum 1.0"),
    ({"out": "/no/such/dir/f.json"}, r"'toy.out': folder '/no/such/dir' does not exist"),
    ({"use_sim_time": True}, r"'toy.use_sim_time' must be false, got true: owns the clock"),
    ({"use_sim_time": "false"}, r"'toy.use_sim_time' must be true or false"),
    ({"start_type_description_service": 1}, r"'toy.start_type_description_service' must be true or false"),
]


@pytest.mark.parametrize(("values", "match"), CASES)
def test_every_kind_of_bad_value_is_refused_naming_it(values, match):
    with pytest.raises(ParamError, match=match):
        Toy.from_values(values, "toy")


def test_builtins_are_checked_not_returned():
    assert "use_sim_time" not in validate_params(Toy.specs(), {"use_sim_time": False}, "toy")
    assert "start_type_description_service" not in validate_params(Toy.specs(), {
        "start_type_description_service": False})


def test_constraints_in_words_and_the_table():
    specs = {s.name: s for s in Toy.specs()}
    assert constraint_text(specs["mode"]) == "one of: x, z"
    assert constraint_text(specs["inner.signs"]) == "2 elements; one of: -1, 1"
    assert constraint_text(specs["flags"]) == "each in [-1, 1]"
    assert constraint_text(specs["names"]) == "2 elements; distinct, non-empty"
    table = markdown_table("toy", Toy.specs())
    assert "| `mode` | `x` | one of: x, z | a mode (settable at run time) |" in table
    assert "| `inner.gain` | `1` | [0, 10] | inner: a gain |" in table and "use_sim_time" not in table


def write(tmp_path, name, body) -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(body) if not isinstance(body, str) else body)
    return str(path)


def test_files_layer_as_rcl_does(tmp_path):
    a = write(tmp_path, "a.yaml", {"toy": {"ros__parameters": {"count": 1, "inner": {"gain": 2.0}}},
                                   "/**": {"ros__parameters": {"mode": "z"}}})
    b = write(tmp_path, "b.yaml", "toy:\n  ros__parameters:\n    count: 2\n    inner.gain: 1e1\n")
    assert load_param_files([a, b], "toy") == {"count": 2, "inner.gain": 10.0, "mode": "z"}
    assert read_param_file(b) == {"toy": {"count": 2, "inner.gain": 10.0}}
    c = write(tmp_path, "c.yaml", {"toy": {"ros__parameters": {"count": 2.5}}})
    with pytest.raises(ParamError, match=r"'toy.count': parameter file .*c.yaml' sets 2.5, but rcl would silently "
                                         r"keep 1 .*: a layer cannot change the type \(integer there, double here\)"):
        load_param_files([a, c], "toy")


def test_yaml_words_are_typed_as_rcl_types_them(tmp_path):
    """rcl reads y, yes, on as true: a node given `mode: y` gets a bool, and so does the offline runner."""
    f = write(tmp_path, "y.yaml", "toy:\n  ros__parameters:\n    mode: y\n    count: 0x10\n")
    assert load_param_files([f], "toy") == {"mode": True, "count": 16}
    with pytest.raises(ParamError, match=r"'toy.mode' must be a string, got True"):
        Toy.from_values(load_param_files([f], "toy"), "toy")


def test_command_line_merges_files_and_rules(tmp_path):
    a = write(tmp_path, "a.yaml", {"toy": {"ros__parameters": {"count": 1, "flags": [0.5]}}})
    argv = ["toy", "--ros-args", "--params-file", a, "-p", "count:=7", "-p", "toy:mode:=z", "-r", "__node:=toy"]
    assert command_line_values(argv, "toy") == {"count": 7, "flags": [0.5], "mode": "z"}
    assert validate_command_line(argv, "toy", Toy.specs())["count"] == 7
    with pytest.raises(ParamError, match=r"'toy.count' = 700 is above its maximum"):
        validate_command_line([*argv, "-p", "count:=700"], "toy", Toy.specs())
    # a later empty list would leave the earlier value in rcl
    b = write(tmp_path, "b.yaml", "toy:\n  ros__parameters:\n    flags: []\n")
    with pytest.raises(ParamError, match=r"'toy.flags': .*b.yaml' sets \[\], .*an empty list does not replace"):
        command_line_values(["--ros-args", "--params-file", a, "--params-file", b], "toy")


def test_loop_period_must_agree_across_the_nodes_sections(tmp_path):
    ok = write(tmp_path, "ok.yaml", {"plant_node": {"ros__parameters": {"control_period": 0.002}},
                                     "controller_node": {"ros__parameters": {"control_period": 0.002}},
                                     "trajectory_node": {"ros__parameters": {"publish_period": 0.002}}})
    check_scenario_files([ok])
    bad = write(tmp_path, "bad.yaml", {"trajectory_node": {"ros__parameters": {"publish_period": 0.001}}})
    with pytest.raises(ParamError, match=r"different periods: 'plant_node.control_period' = 0.002, "
                                         r"'controller_node.control_period' = 0.002, 'trajectory_node.publish_period'"
                                         r" = 0.001"):
        check_scenario_files([ok, bad])
    with pytest.raises(ParamError, match="different periods"):
        command_line_values(["--ros-args", "--params-file", ok, "--params-file", bad], "plant_node")
    # one node's period alone on its command line (no loop files): nothing to compare
    assert command_line_values(["--ros-args", "-p", "control_period:=0.002"], "plant_node") == {
        "control_period": 0.002}


def test_dump_leaves_empty_lists_out_and_reads_back(tmp_path):
    p = Toy.from_values({"count": 5})
    text = dump_param_file({"toy": p})
    assert "flags" not in text
    path = write(tmp_path, "dump.yaml", text)
    assert Toy.from_values(load_param_files([path], "toy"), "toy") == p
