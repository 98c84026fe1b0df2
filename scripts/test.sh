#!/usr/bin/env bash
# The whole test suite: sets up the environment on first use, lints, then runs pytest.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/bootstrap.sh"
# shellcheck source=/dev/null
source "$root/scripts/env.sh"
cd "$root"
ruff check .
python -m pytest "$@"
