"""Every package's package.xml declares what its Python code imports, as rosdep keys (rosdep installs them).

The imports are read with ast from each package's modules and launch files (run-time dependencies) and
from its test/ folder (test dependencies); workspace and ROS packages are keys of their own name, the
others come from KEYS. A new third-party import fails here until KEYS says which key installs it.
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import get_packages_with_prefixes

SRC = Path(__file__).resolve().parent.parent / "src"
PACKAGES = sorted(p.parent.name for p in SRC.glob("*/package.xml"))

# Third-party imports -> rosdep key: Debian's python3-* package where Debian has one, else rosdep's
# convention for a PyPI-only package (python3-<name>-pip). launch/launch_ros are ROS packages that
# are not on this machine's ament index (no wheels), so they are named here too.
KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "numba": "python3-numba",
    "scipy": "python3-scipy",
    "matplotlib": "python3-matplotlib",
    "pandas": "python3-pandas",
    "distributed": "python3-distributed",
    "pytest": "python3-pytest",
    "mcap": "python3-mcap-pip",
    "mcap_ros2": "python3-mcap-ros2-support-pip",
    "rosbags": "python3-rosbags-pip",
    "launch": "launch",
    "launch_ros": "launch_ros",
}

def imports(files: list[Path]) -> set[str]:
    """Top-level names of the absolute imports in `files` (relative imports are the package's own)."""
    names: set[str] = set()
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def declared(package_xml: Path) -> tuple[set[str], set[str]]:
    """(run-time keys, test-only keys) of a package.xml."""
    root = ET.parse(package_xml).getroot()
    run = {e.text.strip() for tag in ("depend", "exec_depend") for e in root.iter(tag) if e.text}
    test = {e.text.strip() for e in root.iter("test_depend") if e.text}
    return run, test


def rosdep_key(module: str, ros_packages: set[str]) -> str | None:
    """The key that provides `module`; None for the standard library."""
    if module in sys.stdlib_module_names:
        return None
    if module in KEYS:
        return KEYS[module]
    if module in ros_packages:
        return module
    raise KeyError(module)


def missing_keys(package_dir: Path, ros_packages: set[str]) -> list[str]:
    """One line per import of the package that its package.xml does not cover (empty: complete)."""
    name = package_dir.name
    run, test = declared(package_dir / "package.xml")
    test_dir = package_dir / "test"
    code = [f for f in package_dir.rglob("*.py") if test_dir not in f.parents and f.name != "setup.py"]
    tests = list(test_dir.rglob("*.py")) if test_dir.is_dir() else []
    local = {f.stem for f in tests}  # test helpers imported by the tests beside them
    problems = []
    for kind, files, allowed in (("run-time", code, run), ("test", tests, run | test)):
        for module in sorted(imports(files) - {name} - local):
            try:
                key = rosdep_key(module, ros_packages)
            except KeyError:
                problems.append(f"{name}: imports {module!r}, which has no rosdep key in KEYS "
                                 "(add it, with the key that installs it)")
                continue
            if key is not None and key not in allowed:
                tag = "exec_depend" if kind == "run-time" else "test_depend"
                problems.append(f"{name}: {kind} import {module!r} needs <{tag}>{key}</{tag}> in package.xml")
    return problems


def unused_keys(package_dir: Path, ros_packages: set[str]) -> list[str]:
    """Declared keys that no code or test of the package imports (stale entries)."""
    name = package_dir.name
    run, test = declared(package_dir / "package.xml")
    used = set()
    for module in imports(list(package_dir.rglob("*.py"))) - {name}:
        try:
            used.add(rosdep_key(module, ros_packages))
        except KeyError:
            pass  # reported by missing_keys
    return [f"{name}: declares {key} but imports nothing from it" for key in sorted((run | test) - used)]


@pytest.fixture(scope="module")
def ros_packages() -> set[str]:
    return set(get_packages_with_prefixes()) | set(PACKAGES)


def test_every_package_is_checked():
    assert {"rrr3_model", "rrr3_control", "rrr3_sim", "rrr3_trajectory", "rrr3_ros", "rrr3_bringup"} <= set(PACKAGES)


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_lists_every_import(package, ros_packages):
    assert missing_keys(SRC / package, ros_packages) == []


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_lists_nothing_unused(package, ros_packages):
    assert unused_keys(SRC / package, ros_packages) == []


def _package(tmp_path: Path, deps: str, code: str, test_code: str = "") -> Path:
    d = tmp_path / "demo_pkg"
    (d / "demo_pkg").mkdir(parents=True)
    (d / "package.xml").write_text(f'<package format="3"><name>demo_pkg</name>{deps}</package>')
    (d / "demo_pkg" / "core.py").write_text(code)
    if test_code:
        (d / "test").mkdir()
        (d / "test" / "test_core.py").write_text(test_code)
    return d


def test_a_missing_key_is_named_with_its_package(tmp_path):
    d = _package(tmp_path, "<exec_depend>rclpy</exec_depend>",
                 "import numpy as np\nimport rclpy.node\nfrom demo_pkg import core\nfrom . import x\n",
                 "import pytest\nimport yaml\n")
    assert missing_keys(d, {"rclpy"}) == [
        "demo_pkg: run-time import 'numpy' needs <exec_depend>python3-numpy</exec_depend> in package.xml",
        "demo_pkg: test import 'pytest' needs <test_depend>python3-pytest</test_depend> in package.xml",
        "demo_pkg: test import 'yaml' needs <test_depend>python3-yaml</test_depend> in package.xml",
    ]


def test_a_test_depend_does_not_cover_run_time_code(tmp_path):
    d = _package(tmp_path, "<test_depend>python3-scipy</test_depend>", "from scipy import linalg\n")
    assert missing_keys(d, set()) == [
        "demo_pkg: run-time import 'scipy' needs <exec_depend>python3-scipy</exec_depend> in package.xml"]


def test_an_unknown_third_party_import_asks_for_a_key(tmp_path):
    d = _package(tmp_path, "", "import torch\n")
    assert missing_keys(d, set()) == [
        "demo_pkg: imports 'torch', which has no rosdep key in KEYS (add it, with the key that installs it)"]


def test_a_stale_key_is_reported(tmp_path):
    d = _package(tmp_path, "<exec_depend>python3-numpy</exec_depend><exec_depend>std_msgs</exec_depend>",
                 "import numpy\n")
    assert unused_keys(d, {"std_msgs"}) == ["demo_pkg: declares std_msgs but imports nothing from it"]
