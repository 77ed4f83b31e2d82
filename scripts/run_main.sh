#!/usr/bin/env bash
# The main job (README): set up, run the full rig on the paper's observer-based scenario
# (Figure 7, config/fig7.yaml) as ROS 2 nodes over Fast DDS in lockstep, record it to an MCAP
# bag, and write its report (metrics JSON, Markdown, plots).
#
#   bash scripts/run_main.sh [OUT]      # OUT defaults to bags/main
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
out="${1:-bags/main}"

bash scripts/setup.sh
# shellcheck source=scripts/env.sh
source scripts/env.sh
venv="${HYDRO_VENV:-$root/.venv}"

rm -rf "$out"
"$venv/bin/hydro" run config/fig7.yaml --out "$out/run"
"$venv/bin/hydro" report "$out/run" --out "$out/report"
echo "main job: bag $out/run, report $out/report/report.md"
