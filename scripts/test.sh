#!/usr/bin/env bash
# Run the test suite (installs what it needs the first time). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
DPC_TEST_PACKAGES=1 bash scripts/bootstrap.sh
exec .venv/bin/python -m pytest -q -n 2 "$@"
