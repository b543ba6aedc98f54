#!/usr/bin/env bash
# Runs the whole test suite (physics, CLI, ROS node, CAN bridge, bags) in .venv.
# Extra arguments go to pytest (e.g. tests/sim -k lash).
# Two pytest-xdist workers, one test file per work unit (tests/conftest.py says in which
# order); DRIVELINE_TEST_WORKERS=0 (or -n 0 among the arguments) runs in this one process.
set -euo pipefail
cd "$(dirname "$0")"
source tools/venv.sh test
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
set +e
python -m pytest -q -ra -n "${DRIVELINE_TEST_WORKERS:-2}" --dist loadfile --no-loadscope-reorder "$@"
rc=$?
set -e
if [ "$rc" = 5 ]; then echo "test.sh: pytest collected no tests" >&2; exit 1; fi
exit "$rc"
