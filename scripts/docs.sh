#!/usr/bin/env bash
# Regenerate the generated docs (docs/recipes.md, docs/hooks.md, docs/plugins/*.md
# but quickstart.md) from the code, with only dpc's built-in plugins loaded.
# `bash scripts/docs.sh --check` only lists stale files (exit 1 if any).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec env -u DPC_DISABLED_PLUGINS DPC_PLUGIN_AUTOLOAD=0 .venv/bin/python -m dpc.docgen "$@" docs
