#!/usr/bin/env bash
# The whole test suite: sets up the environment on first use, lints (ruff), type-checks (mypy) while the
# numba kernels compile (once, so test processes load them from the cache), then runs pytest on both
# cores (pytest-xdist, one test file per worker at a time: a file's ROS domains and module fixtures stay
# together; EA_TEST_WORKERS=0 runs everything in this process). Extra arguments go to pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
# shellcheck source=/dev/null
source "$root/scripts/env.sh"
cd "$root"
ruff check .
python -c 'from ea_bringup.warmup import ensure_warm; ensure_warm()' &
warm=$!
mypy || { wait "$warm" || true; exit 1; }
wait "$warm"
python -m pytest -n "${EA_TEST_WORKERS:-2}" --dist loadfile --durations=25 "$@"
