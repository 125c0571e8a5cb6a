#!/usr/bin/env bash
# Run the test suite (installs what it needs the first time). Extra arguments go to pytest.
# Two passes: everything but the wall-clock tests on 2 workers, then the tests marked
# `realtime` (loopback emulators, ITP timing) alone, so that they do not compete with
# the rest of the suite for the CPU. pytest's exit 5 ("no tests selected") in one pass
# is fine when the other pass ran tests.
set -euo pipefail
cd "$(dirname "$0")/.."
DPC_TEST_PACKAGES=1 bash scripts/bootstrap.sh
parallel=0
.venv/bin/python -m pytest -q -n 2 -m "not realtime" "$@" || parallel=$?
if [ "$parallel" -ne 0 ] && [ "$parallel" -ne 5 ]; then
    exit "$parallel"
fi
# A wall-clock test's one failure is run once more (and shows as "rerun" in the summary):
# on a 2-core machine a scheduling stall of ~100 ms (seen in a loaded VM) is not the
# code's; a second failure is.
rerun=()
if .venv/bin/python -c 'import pytest_rerunfailures' 2>/dev/null; then
    rerun=(--reruns 1 --reruns-delay 2 -rfER)  # -rR names each rerun test in the summary
fi
serial=0
.venv/bin/python -m pytest -q -p no:xdist -m realtime "${rerun[@]}" "$@" || serial=$?
if [ "$serial" -eq 5 ]; then
    exit "$parallel"  # 0 if the first pass ran tests, 5 if neither did
fi
exit "$serial"
