#!/usr/bin/env bash
# The main job on the built-in reference vehicle: the nominal snap-start.
# Prints the peak-torque table and the paper-vs-model targets, writes plots + CSV to out/.
# Extra arguments go to `driveline simulate` (e.g. --json, --scenario snap_start_reverse).
set -euo pipefail
cd "$(dirname "$0")"
source tools/venv.sh run
exec driveline simulate --out out/snap_start "$@"
