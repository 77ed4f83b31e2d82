#!/usr/bin/env bash
# The project's test command (README, .ci/run): set up the venv, then lint, type-check and test.
#
#   bash scripts/test.sh [pytest arguments...]
#
# ruff, the commit-message check, mypy and pytest all run, and the command fails if any of
# them fails.  pytest's exit
# status 5 ("no tests collected") is a failure too.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

bash scripts/setup.sh
if [ -z "${ROS_LOG_DIR:-}" ]; then  # a log folder of this run's own, removed when it ends
  ROS_LOG_DIR="$(mktemp -d "${TMPDIR:-/tmp}/hydro-test-roslog.XXXXXX")"
  export ROS_LOG_DIR
  trap 'rm -rf "$ROS_LOG_DIR"' EXIT
fi
# shellcheck source=scripts/env.sh
source scripts/env.sh
venv="${HYDRO_VENV:-$root/.venv}"

failed=()

echo "== ruff check"
"$venv/bin/ruff" check . || failed+=(ruff)

echo "== commit messages"
"$venv/bin/python" scripts/check_commits.py || failed+=(commits)

echo "== mypy"
"$venv/bin/mypy" || failed+=(mypy)

echo "== pytest"
status=0
"$venv/bin/python" -m pytest "$@" || status=$?
if [ "$status" -eq 5 ]; then
  echo "pytest collected no tests: that is a failure here" >&2
  failed+=(pytest)
elif [ "$status" -ne 0 ]; then
  failed+=(pytest)
fi

if [ "${#failed[@]}" -gt 0 ]; then
  echo "FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "all checks passed"
