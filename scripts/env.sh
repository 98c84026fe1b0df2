# Source me: the environment every script and test of this project runs in.
# DDS stays on this host (LOCALHOST discovery); each run picks its own ROS_DOMAIN_ID.
_ea_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ -n "${ROS_DISTRO:-}" ] || { [ -n "${AMENT_PREFIX_PATH:-}" ] && [ "$AMENT_PREFIX_PATH" != "$_ea_root/.venv" ]; }; then
  echo "env.sh: note: a system ROS 2 is sourced (${AMENT_PREFIX_PATH:-ROS_DISTRO=$ROS_DISTRO}); this shell now uses" \
       "the project's own ROS 2 from $_ea_root/.venv (AMENT_PREFIX_PATH replaced, ROS_DISTRO unset)." >&2
  unset ROS_DISTRO
fi
export EA_SYSTEM_ROS_WARNED=1
export VIRTUAL_ENV="$_ea_root/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV"
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
# Bytecode is cached outside the source tree (which stays free of __pycache__), so that no process recompiles
# the workspace's sources at each start (~0.06 s of CPU per node process, five per flight).
unset PYTHONDONTWRITEBYTECODE
export PYTHONPYCACHEPREFIX="$_ea_root/.venv/var/cache/pycache"
unset _ea_root
