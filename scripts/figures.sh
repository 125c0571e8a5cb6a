#!/usr/bin/env bash
# Measure the set-up time and the speed figures the READMEs quote, on this machine,
# and rewrite their marked blocks (benchmarks/bench_figures.py; the record is
# benchmarks/figures.json). Commit first: the set-up is timed on a fresh clone of HEAD.
# Takes a few minutes; options go to the script (e.g. --skip-setup, --repeats 5).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec nice .venv/bin/python benchmarks/bench_figures.py --write "$@"
