# Source me: activates the venv and the colcon workspace (AMENT_PREFIX_PATH, PYTHONPATH, and PATH with
# the workspace's `rrr3` command).
_rrr3_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
. "$_rrr3_root/.venv/bin/activate"
# The Jazzy wheels keep their ament prefix in the venv itself.
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# The wheels' bootstrap re-executes every Python process once to set LD_LIBRARY_PATH; set it here once
# instead (what the bootstrap computes), so that each node starts in one exec, about 50 ms sooner.
if [ -z "${_ROS_WHEELS_BOOTSTRAP_COMPLETE:-}" ]; then
  LD_LIBRARY_PATH="$(python -c 'import os; print(os.environ.get("LD_LIBRARY_PATH", ""))')"
  export LD_LIBRARY_PATH _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
fi
# shellcheck disable=SC1091
. "$_rrr3_root/install/setup.bash"
unset _rrr3_root
