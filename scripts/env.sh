# shellcheck shell=bash
# Source this file (`source scripts/env.sh`) before running nodes, tools or tests by hand.
#
# - ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: DDS discovery stays on this machine (always set).
# - FASTRTPS_DEFAULT_PROFILES_FILE / FASTDDS_DEFAULT_PROFILES_FILE: config/fastdds_localhost.xml
#   (shared memory + loopback-only UDP, faster initial announcements), unless already set.
# - ROS_DOMAIN_ID: a free id in 1..100 (scripts/ros_domain.py), unless already set.
# - ROS_LOG_DIR: one folder per user, ${TMPDIR:-/tmp}/hydro-roslog-<uid> (mode 700, reused by
#   every shell that sources this; a fresh mktemp folder if that name is not a folder of
#   ours), unless already set. It holds ROS's log files as ~/.ros/log would, and nothing
#   removes them: `rm -rf "$ROS_LOG_DIR"` clears them. scripts/test.sh uses a folder of its
#   own and removes it when it ends.
# - AMENT_PREFIX_PATH: the venv prefix added, so that ament_index_python finds the ROS packages
#   installed from wheels and the hydro_* packages (scripts/setup.sh registers them there).
# - PATH: the venv's bin/ first (hydro, hydro_plant_node, ...).
# Nothing here exits or sets shell options, so it is safe to source from an interactive shell.

_hydro_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")/.." && pwd)"
_hydro_venv="${HYDRO_VENV:-$_hydro_root/.venv}"

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_hydro_root/config/fastdds_localhost.xml}"
export FASTDDS_DEFAULT_PROFILES_FILE="${FASTDDS_DEFAULT_PROFILES_FILE:-$FASTRTPS_DEFAULT_PROFILES_FILE}"

if [ -z "${ROS_LOG_DIR:-}" ]; then
  _hydro_log="${TMPDIR:-/tmp}/hydro-roslog-$(id -u)"
  mkdir -p -m 700 "$_hydro_log" 2>/dev/null || true
  if [ -d "$_hydro_log" ] && [ ! -L "$_hydro_log" ] && [ -O "$_hydro_log" ]; then
    ROS_LOG_DIR="$_hydro_log"
  else  # someone else's, or not a folder: one of our own
    ROS_LOG_DIR="$(mktemp -d "${TMPDIR:-/tmp}/hydro-roslog.XXXXXX")"
  fi
  export ROS_LOG_DIR
  unset _hydro_log
fi

if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  if [ -x "$_hydro_venv/bin/python" ]; then
    ROS_DOMAIN_ID="$("$_hydro_venv/bin/python" "$_hydro_root/scripts/ros_domain.py")"
  else
    ROS_DOMAIN_ID=$(( (RANDOM % 100) + 1 ))
  fi
  export ROS_DOMAIN_ID
fi

case ":${AMENT_PREFIX_PATH:-}:" in
  *":$_hydro_venv:"*) ;;
  *) export AMENT_PREFIX_PATH="$_hydro_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac

case ":${PATH}:" in
  *":$_hydro_venv/bin:"*) ;;
  *) export PATH="$_hydro_venv/bin:$PATH" ;;
esac

unset _hydro_root _hydro_venv
