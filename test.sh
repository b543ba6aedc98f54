#!/usr/bin/env bash
# Runs the whole test suite (physics, CLI, ROS node, CAN bridge, bags) in .venv.
# Extra arguments go to pytest (e.g. tests/sim -k lash).
set -euo pipefail
cd "$(dirname "$0")"
source tools/venv.sh test
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
set +e
python -m pytest -q -ra "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then echo "test.sh: pytest collected no tests" >&2; exit 1; fi
exit "$rc"
