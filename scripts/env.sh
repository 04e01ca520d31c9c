# Source me: activates the venv and the colcon workspace (AMENT_PREFIX_PATH, PYTHONPATH, and PATH with
# the workspace's `rrr3` command).
_rrr3_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
. "$_rrr3_root/.venv/bin/activate"
# The Jazzy wheels keep their ament prefix in the venv itself.
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
# shellcheck disable=SC1091
. "$_rrr3_root/install/setup.bash"
unset _rrr3_root
