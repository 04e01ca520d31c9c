"""The robot description: one immutable `RobotParams`, loaded from YAML and validated.

Only this module reads robot files; everything else takes a `RobotParams`. The file is checked here
(rrr3_model.checks), once; `with_payload` and `with_gravity` take checked values (plant_params checks
them: mass and inertia >= 0, gravity two finite numbers).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from rrr3_model import checks


class RobotParamsError(ValueError):
    """A robot description is missing a field or holds a bad value (the message names it)."""


@dataclass(frozen=True)
class LinkInertia:
    """Mass, inertia about the centre of mass, and CoM distance along the link from its proximal joint."""

    mass: float
    inertia: float
    com: float


@dataclass(frozen=True)
class Friction:
    """Joint friction torque -(viscous * w + coulomb * tanh(w / coulomb_smoothing)), w the joint's relative rate."""

    active_viscous: float = 0.0
    active_coulomb: float = 0.0
    passive_viscous: float = 0.0
    passive_coulomb: float = 0.0
    coulomb_smoothing: float = 1e-3

    @property
    def any(self) -> bool:
        return any(
            v != 0.0
            for v in (self.active_viscous, self.active_coulomb, self.passive_viscous, self.passive_coulomb)
        )


@dataclass(frozen=True)
class RobotParams:
    """The 3-RRR manipulator (paper Sections II, VI). Arrays are read-only."""

    base_joints: np.ndarray  # (3, 2) O_i, eq. 7
    l1: float
    l2: float
    l3: float
    platform_joint_angles: np.ndarray  # (3,) phi_i - phi, eq. 6
    proximal: LinkInertia
    distal: LinkInertia
    platform_mass: float
    platform_inertia: float
    payload_mass: float = 0.0
    payload_inertia: float = 0.0
    gravity: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(2)))
    friction: Friction = field(default_factory=Friction)

    @property
    def platform_total_mass(self) -> float:
        return self.platform_mass + self.payload_mass

    @property
    def platform_total_inertia(self) -> float:
        return self.platform_inertia + self.payload_inertia

    def with_payload(self, mass: float, inertia: float) -> RobotParams:
        """A copy carrying another payload (the paper's 'different loading conditions'): kg, kg m^2, >= 0."""
        return replace(self, payload_mass=float(mass), payload_inertia=float(inertia))

    def with_gravity(self, gravity: Any) -> RobotParams:
        """A copy with another in-plane gravity vector (two finite numbers, m/s^2)."""
        return replace(self, gravity=_frozen(gravity))


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _number(name: str, value: Any, **bounds: float) -> float:
    return checks.number(f"robot parameter '{name}'", value, error=RobotParamsError, **bounds)


def _check_pos(name: str, value: Any) -> float:
    return _number(name, value, above=0.0)


def _check_nonneg(name: str, value: Any) -> float:
    return _number(name, value, low=0.0)


def _vector(name: str, value: Any, n: int) -> np.ndarray:
    values = checks.items(f"robot parameter '{name}'", value, n, RobotParamsError)
    return _frozen([_number(f"{name}[{i}]", v) for i, v in enumerate(values)])


def _section(data: Mapping[str, Any], name: str, keys: set[str], required: set[str]) -> Mapping[str, Any]:
    sec = data.get(name, {})
    if not isinstance(sec, Mapping):
        raise RobotParamsError(f"robot parameter '{name}' must be a mapping, got {sec!r}")
    unknown = set(sec) - keys
    if unknown:
        raise RobotParamsError(f"unknown key '{name}.{sorted(unknown)[0]}' (allowed: {sorted(keys)})")
    missing = required - set(sec)
    if missing:
        raise RobotParamsError(f"missing key '{name}.{sorted(missing)[0]}'")
    return sec


def _link(data: Mapping[str, Any], name: str, length: float) -> LinkInertia:
    sec = _section(data, name, {"mass", "inertia", "com"}, {"mass", "inertia", "com"})
    com = _check_nonneg(f"{name}.com", sec["com"])
    if com > length:
        raise RobotParamsError(f"robot parameter '{name}.com' = {com} lies beyond the link length {length}")
    return LinkInertia(_check_pos(f"{name}.mass", sec["mass"]), _check_pos(f"{name}.inertia", sec["inertia"]), com)


_TOP_KEYS = {
    "base_joints", "l1", "l2", "l3", "platform_joint_angles", "proximal", "distal",
    "platform", "payload", "gravity", "friction",
}


def robot_from_dict(data: Mapping[str, Any]) -> RobotParams:
    """Build and validate a `RobotParams` from the YAML mapping (see robot.yaml for the keys)."""
    if not isinstance(data, Mapping):
        raise RobotParamsError(f"a robot description must be a mapping, got {type(data).__name__}")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise RobotParamsError(f"unknown key '{sorted(unknown)[0]}' (allowed: {sorted(_TOP_KEYS)})")
    for key in ("base_joints", "l1", "l2", "l3", "platform_joint_angles", "proximal", "distal", "platform"):
        if key not in data:
            raise RobotParamsError(f"missing key '{key}'")
    base = checks.items("robot parameter 'base_joints' (3 points [x, y])", data["base_joints"], 3, RobotParamsError)
    base_arr = _frozen(np.stack([_vector(f"base_joints[{i}]", p, 2) for i, p in enumerate(base)]))
    l1, l2, l3 = (_check_pos(k, data[k]) for k in ("l1", "l2", "l3"))
    plat = _section(data, "platform", {"mass", "inertia"}, {"mass", "inertia"})
    load = _section(data, "payload", {"mass", "inertia"}, set())
    fr = _section(data, "friction", {f.name for f in Friction.__dataclass_fields__.values()}, set())
    friction = Friction(**{k: _check_nonneg(f"friction.{k}", v) for k, v in fr.items()})
    _check_pos("friction.coulomb_smoothing", friction.coulomb_smoothing)
    return RobotParams(
        base_joints=base_arr,
        l1=l1,
        l2=l2,
        l3=l3,
        platform_joint_angles=_vector("platform_joint_angles", data["platform_joint_angles"], 3),
        proximal=_link(data, "proximal", l1),
        distal=_link(data, "distal", l2),
        platform_mass=_check_pos("platform.mass", plat["mass"]),
        platform_inertia=_check_pos("platform.inertia", plat["inertia"]),
        payload_mass=_check_nonneg("payload.mass", load.get("mass", 0.0)),
        payload_inertia=_check_nonneg("payload.inertia", load.get("inertia", 0.0)),
        gravity=_vector("gravity", data.get("gravity", [0.0, 0.0]), 2),
        friction=friction,
    )


def load_robot(path: str | Path | None = None) -> RobotParams:
    """Load a robot YAML file; `None` loads the paper's robot shipped with this package."""
    if path is None:
        text = resources.files("rrr3_model").joinpath("robot.yaml").read_text()
        source = "rrr3_model/robot.yaml"
    else:
        p = Path(path)
        if not p.is_file():
            raise RobotParamsError(f"robot file '{p}' does not exist")
        try:
            text, source = p.read_text(), str(p)
        except UnicodeDecodeError:
            raise RobotParamsError(f"robot file '{p}' is not a text file") from None
        except OSError as exc:
            raise RobotParamsError(f"robot file '{p}' cannot be read: {exc.strerror}") from None
    return _parsed(text, source)


@functools.lru_cache(maxsize=32)
def _parsed(text: str, source: str) -> RobotParams:
    """The robot of a file's text, parsed and checked once per text: a study loads the same file for every run,
    and the YAML parser costs more than a run's packing. RobotParams is immutable, so one object serves all
    (refusals are not cached: each call raises anew)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RobotParamsError(f"robot file '{source}' is not valid YAML: {exc}") from None
    try:
        return robot_from_dict(data)
    except RobotParamsError as exc:
        raise RobotParamsError(f"{source}: {exc}") from None


def paper_robot() -> RobotParams:
    """The paper's robot (Section VI), as shipped in robot.yaml."""
    return load_robot(None)
