"""What `launch/scenario.launch.py` starts, as data: the nodes and one parameter file for all of them.

Kept apart from the launch file (which imports `launch`, absent where ROS comes from PyPI wheels) so
that the choices are tested everywhere. The launch arguments arrive as strings; every bad one is
refused with a one-line ValueError naming it, before any node starts.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rrr3_ros.param_spec import dump_param_file

from rrr3_bringup.experiment import MODES, run_parameters
from rrr3_bringup.matrix import CONTROLLERS, DISTURBANCES, PATHS, scenario
from rrr3_bringup.offline import Scenario, ScenarioSetup, load_scenario

NODES = {  # node name -> (package, executable)
    "plant_node": ("rrr3_sim", "plant_node"),
    "controller_node": ("rrr3_control", "controller_node"),
    "trajectory_node": ("rrr3_trajectory", "trajectory_node"),
    "recorder": ("rrr3_bag", "recorder_node"),
}
PATH_END = "path_end"

# name -> (default, description), as `ros2 launch rrr3_bringup scenario.launch.py --show-args` lists them.
ARGUMENTS = {
    "path": ("triangle", f"path layer: {' or '.join(PATHS)} (config/paper/path_<path>.yaml)"),
    "disturbance": ("constant", f"disturbance layer: {', '.join(DISTURBANCES)} (dist_<disturbance>.yaml)"),
    "controller": ("pid_afc", f"controller layer: {' or '.join(CONTROLLERS)} (ctrl_<controller>.yaml)"),
    "gravity": ("false", "true: add the gravity.yaml layer (in-plane gravity along -y)"),
    "params_file": ("", "your own parameter file, layered last (sections by node name); empty: none"),
    "mode": ("lockstep", "timing_mode of every node: lockstep (deterministic) or realtime (wall timers)"),
    "duration": (PATH_END, f"s of simulated time after which the plant stops and the launch ends; "
                 f"{PATH_END}: the path's duration; 0: run until stopped"),
    "record": ("", "record the run to this .mcap file (its params.yaml is written beside it); empty: no"),
    "composed": ("false", "true: all nodes in one process (rrr3_bringup loop_container), one executor"),
    "controller_node": ("true", "false: start no controller_node, for your own controller "
                        "(reads joint_states, joint_accelerations, joint_setpoint; writes joint_commands)"),
    "viewer": ("false", "true: also RViz with share/rrr3_bringup/rviz/rrr3.rviz and a static transform world -> "
               "rrr3_base (rviz2 and tf2_ros of a full ROS install)"),
}
# The viewer's processes: (package, executable, arguments); the static transform makes frame `world` known to TF.
VIEWER = (("tf2_ros", "static_transform_publisher", ("--frame-id", "world", "--child-frame-id", "rrr3_base")),
          ("rviz2", "rviz2", ("-d", "<share>/rviz/rrr3.rviz")))


@dataclass(frozen=True)
class LoopLaunch:
    """The nodes to start (names as in NODES) and the one parameter file they all read."""

    scenario: Scenario
    nodes: tuple[str, ...]
    params_yaml: str
    params_path: Path  # where the launch writes params_yaml: beside the recording, else in the given folder
    composed: bool
    viewer: bool = False


def _flag(name: str, text: str) -> bool:
    if text not in ("true", "false"):
        raise ValueError(f"launch argument {name} must be true or false, got {text!r}")
    return text == "true"


def _samples(text: str, setup: ScenarioSetup) -> int | None:
    """Samples k = 0..n-1 the plant runs (the runner's convention); None: until stopped."""
    if text == PATH_END:
        return setup.n_samples
    try:
        seconds = float(text)
    except ValueError:
        seconds = -1.0
    if not seconds >= 0.0:
        raise ValueError(f"launch argument duration must be {PATH_END} or seconds >= 0, got {text!r}")
    return round(seconds / setup.plant.config.control_period) + 1 if seconds > 0.0 else None


def loop_launch(args: dict[str, str], folder: Path) -> LoopLaunch:
    """The launch for these launch arguments (missing ones take their ARGUMENTS default); the parameter
    file and the nodes' exit summaries go beside the recording, or into `folder` when there is none
    (created here: the parameters name files in it, which validation checks can be written)."""
    unknown = sorted(set(args) - set(ARGUMENTS))
    if unknown:
        raise ValueError(f"unknown launch argument(s) {', '.join(unknown)} (known: {', '.join(ARGUMENTS)})")
    a = {name: args.get(name, default) for name, (default, _) in ARGUMENTS.items()}
    if a["mode"] not in MODES:
        raise ValueError(f"launch argument mode must be lockstep or realtime, got {a['mode']!r}")
    sc = scenario(a["path"], a["disturbance"], a["controller"], _flag("gravity", a["gravity"]))
    if a["params_file"]:
        extra = Path(a["params_file"]).expanduser().resolve()
        if not extra.is_file():
            raise ValueError(f"launch argument params_file: no such file {str(extra)!r}")
        sc = Scenario(f"{sc.name}+{extra.stem}", (*sc.param_files, extra))
    setup = load_scenario(sc)  # refuse a bad layer (naming its file and key) before anything starts
    record = Path(a["record"]).expanduser().resolve() if a["record"] else None
    if record is not None and record.suffix != ".mcap":
        raise ValueError(f"launch argument record must name a .mcap file, got {a['record']!r}")
    composed = _flag("composed", a["composed"])
    own_controller = not _flag("controller_node", a["controller_node"])
    n_samples = _samples(a["duration"], setup)
    folder = record.parent if record is not None else folder
    folder.mkdir(parents=True, exist_ok=True)
    # The runner's parameters for this run (a controller of your own takes controller_node's place as
    # the reader every writer waits for).
    params = run_parameters(sc, a["mode"], n_samples or 1, folder, "composed" if composed else "separate", record)
    if n_samples is None:
        params["plant_node"]["duration"] = 0.0
    nodes = [n for n in ("recorder", "controller_node", "trajectory_node", "plant_node")
             if n in params and not (own_controller and n == "controller_node")]
    return LoopLaunch(sc, tuple(nodes), dump_param_file(params), folder / "params.yaml", composed,
                      _flag("viewer", a["viewer"]))
