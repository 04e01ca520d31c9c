"""robot.yaml holds the paper's robot; a bad robot file is refused with an error naming the field."""

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rrr3_model.params import RobotParamsError, load_robot, paper_robot, robot_from_dict

SHIPPED = Path(__file__).resolve().parents[1] / "rrr3_model" / "robot.yaml"


def shipped_dict() -> dict[str, Any]:
    return yaml.safe_load(SHIPPED.read_text())


def test_paper_values():
    r = paper_robot()
    # Section II eq. 6-7 and Section VI (the second m/I pair printed there is the distal links).
    np.testing.assert_allclose(r.base_joints, [[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(3.0) / 2.0]], atol=1e-15)
    assert (r.l1, r.l2, r.l3) == (0.5, 0.5, 0.2)
    np.testing.assert_allclose(r.platform_joint_angles, [math.pi / 6, 5 * math.pi / 6, -math.pi / 2], atol=1e-15)
    assert (r.proximal.mass, r.proximal.inertia) == (0.5, 0.05)
    assert (r.distal.mass, r.distal.inertia) == (0.3, 0.01)
    assert (r.platform_mass, r.platform_inertia) == (1.0, 0.1)
    assert 0.0 < r.proximal.com < r.l1 and 0.0 < r.distal.com < r.l2
    assert (r.payload_mass, r.payload_inertia) == (0.0, 0.0)
    np.testing.assert_array_equal(r.gravity, [0.0, 0.0])  # horizontal plane by default (the paper scenarios)
    assert not r.friction.any


def test_load_robot_default_is_the_shipped_file():
    default, explicit = load_robot(None), load_robot(SHIPPED)
    for f in dataclasses.fields(default):
        a, b = getattr(default, f.name), getattr(explicit, f.name)
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, f.name


def test_a_file_is_parsed_once_per_text_and_refused_every_time(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text(SHIPPED.read_text())
    first = load_robot(path)
    assert load_robot(path) is first  # immutable: one object for every run of a study
    d = shipped_dict()
    d["l3"] = 0.25
    path.write_text(yaml.safe_dump(d))
    assert load_robot(path).l3 == 0.25 and first.l3 == 0.2  # a changed file is read anew
    d["l3"] = -1.0
    path.write_text(yaml.safe_dump(d))
    for _ in range(2):
        with pytest.raises(RobotParamsError, match="'l3'"):
            load_robot(path)


def test_arrays_are_read_only():
    r = paper_robot()
    for a in (r.base_joints, r.platform_joint_angles, r.gravity):
        with pytest.raises(ValueError):
            a[0] = 1.0


def test_payload_and_gravity_copies():
    r = paper_robot()
    loaded = r.with_payload(2.0, 0.3)
    assert loaded.platform_total_mass == pytest.approx(r.platform_mass + 2.0)
    assert loaded.platform_total_inertia == pytest.approx(r.platform_inertia + 0.3)
    assert r.payload_mass == 0.0  # the original is unchanged
    g = r.with_gravity([0.0, -9.81])
    np.testing.assert_array_equal(g.gravity, [0.0, -9.81])
    assert not g.gravity.flags.writeable


def _set(d: dict[str, Any], dotted: str, value: Any) -> None:
    *path, last = dotted.split(".")
    for k in path:
        d = d[k]
    d[last] = value


def _delete(d: dict[str, Any], dotted: str) -> None:
    *path, last = dotted.split(".")
    for k in path:
        d = d[k]
    del d[last]


BAD_VALUES = [
    ("proximal.mass", -0.5, "proximal.mass"),
    ("distal.inertia", 0.0, "distal.inertia"),
    ("platform.mass", -1.0, "platform.mass"),
    ("l1", 0.0, "l1"),
    ("l2", -0.5, "l2"),
    ("l3", 0.0, "l3"),
    ("l1", "half a metre", "l1"),
    ("l2", True, "l2"),
    ("proximal.com", 0.6, "proximal.com"),  # beyond l1 = 0.5
    ("distal.com", -0.1, "distal.com"),
    ("payload.mass", -2.0, "payload.mass"),
    ("friction.active_viscous", -0.1, "friction.active_viscous"),
    ("friction.coulomb_smoothing", 0.0, "friction.coulomb_smoothing"),
    ("gravity", [0.0, -9.81, 0.0], "gravity"),
    ("gravity", 9.81, "gravity"),
    ("base_joints", [[0.0, 0.0], [1.0, 0.0]], "base_joints"),
    ("platform_joint_angles", [0.5, "x", 1.0], "platform_joint_angles[1]"),
    ("proximal", 3.0, "proximal"),
]


@pytest.mark.parametrize(("field", "value", "named"), BAD_VALUES)
def test_bad_value_refused_naming_field(tmp_path, field, value, named):
    d = shipped_dict()
    _set(d, field, value)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(d))
    with pytest.raises(RobotParamsError, match=re.escape(f"'{named}'")) as err:
        load_robot(path)
    assert str(path) in str(err.value)  # the file is named too


@pytest.mark.parametrize("field", ["l1", "proximal.inertia", "gravity[1]"])
def test_non_finite_yaml_value_refused(tmp_path, field):
    text = SHIPPED.read_text()
    key = field.split(".")[-1].split("[")[0]
    if field == "gravity[1]":
        text = text.replace("gravity: [0.0, 0.0]", "gravity: [0.0, .nan]")
    elif field == "l1":
        text = text.replace("l1: 0.5", "l1: .nan")
    else:
        text = text.replace("inertia: 0.05", "inertia: .inf")
    assert ".nan" in text or ".inf" in text
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    with pytest.raises(RobotParamsError, match="finite") as err:
        load_robot(path)
    assert key in str(err.value)


@pytest.mark.parametrize("field", ["l3", "base_joints", "platform", "distal.com", "proximal.mass", "platform.inertia"])
def test_missing_key_refused(field):
    d = shipped_dict()
    _delete(d, field)
    with pytest.raises(RobotParamsError, match=f"missing key '{field}'"):
        robot_from_dict(d)


@pytest.mark.parametrize("field", ["l4", "proximal.length", "friction.stiction", "payload.com"])
def test_unknown_key_refused(field):
    d = shipped_dict()
    _set(d, field, 1.0)
    with pytest.raises(RobotParamsError, match=f"unknown key '{field}'"):
        robot_from_dict(d)


def test_optional_sections_default():
    d = shipped_dict()
    for key in ("payload", "gravity", "friction"):
        del d[key]
    r = robot_from_dict(d)
    assert r.payload_mass == 0.0 and not r.friction.any
    np.testing.assert_array_equal(r.gravity, [0.0, 0.0])


def test_not_yaml_refused(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("l1: [0.5\nl2: {")
    with pytest.raises(RobotParamsError, match="not valid YAML"):
        load_robot(path)


@pytest.mark.parametrize("text", ["", "- 1\n- 2\n", "just a string\n"])
def test_yaml_that_is_not_a_mapping_refused(tmp_path, text):
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    with pytest.raises(RobotParamsError, match="must be a mapping"):
        load_robot(path)


def test_missing_file_refused(tmp_path):
    path = tmp_path / "nowhere.yaml"
    with pytest.raises(RobotParamsError, match="does not exist") as err:
        load_robot(path)
    assert "nowhere.yaml" in str(err.value)


def test_error_is_a_value_error():
    assert issubclass(RobotParamsError, ValueError)


def test_binary_file_refused_naming_it(tmp_path):
    path = tmp_path / "robot.bin"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(RobotParamsError, match=r"robot file .*robot\.bin. is not a text file"):
        load_robot(path)
