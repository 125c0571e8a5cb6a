#!/usr/bin/env bash
# Run the moving-cube job (thesis experiment 2) in the built-in simulated cell and
# print where the report and plots are. Extra arguments go to `dpc run`
# (e.g. --seed 7, --set controller.plugin=pid).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec .venv/bin/dpc run recipes/moving_cube_pose.yaml --out runs/moving_cube_pose "$@"
