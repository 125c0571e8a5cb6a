#!/usr/bin/env bash
# Install what dpc needs on a fresh Debian machine, once: the Debian libraries
# open3d loads (libusb-1.0-0, libgomp1), a virtualenv in .venv, and dpc with its
# test extras (editable). Later calls only check and return quickly.
# DPC_TEST_PACKAGES=1 (scripts/test.sh sets it) also installs what the tests drive:
# chromium + chromium-driver (the live view's browser test) and postgresql (the
# history on a real PostgreSQL server).
set -euo pipefail
cd "$(dirname "$0")/.."

DEBIAN_PACKAGES=(libusb-1.0-0 libgomp1)
TEST_DEBIAN_PACKAGES=(chromium chromium-driver postgresql)
PYTHON=${PYTHON:-python3}

# missing_packages PKG...: the ones dpkg does not have installed
missing_packages() {
  command -v dpkg-query >/dev/null 2>&1 || return 0
  for pkg in "$@"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || echo "$pkg"
  done
}

# apt_install PKG...: install as root with apt-get (one 'apt-get update' per bootstrap)
apt_updated=0
apt_install() {
  [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1 || return 1
  echo "bootstrap: installing Debian packages: $*" >&2
  export DEBIAN_FRONTEND=noninteractive
  if [ "$apt_updated" = 0 ]; then apt-get update -qq >/dev/null || return 1; apt_updated=1; fi
  apt-get install -y -qq --no-install-recommends "$@" >/dev/null
}

mapfile -t missing < <(missing_packages "${DEBIAN_PACKAGES[@]}")
if [ ${#missing[@]} -gt 0 ] && ! apt_install "${missing[@]}"; then
  echo "bootstrap: please install the Debian packages: ${missing[*]} (sudo apt-get install ${missing[*]})" >&2
  exit 1
fi
# The test-only packages are not fatal: without them the browser and PostgreSQL tests
# skip and say why.
if [ "${DPC_TEST_PACKAGES:-0}" = 1 ]; then
  mapfile -t missing < <(missing_packages "${TEST_DEBIAN_PACKAGES[@]}")
  if [ ${#missing[@]} -gt 0 ] && ! apt_install "${missing[@]}"; then
    echo "bootstrap: could not install ${missing[*]}: the browser / PostgreSQL tests will skip" >&2
  fi
fi

if ! "$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)'; then
  echo "bootstrap: dpc needs Python >= 3.11 (found $("$PYTHON" --version 2>&1))" >&2
  exit 1
fi

if [ ! -x .venv/bin/python ]; then
  echo "bootstrap: creating .venv" >&2
  "$PYTHON" -m venv .venv
fi

stamp=.venv/.dpc-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! .venv/bin/python -c 'import dpc, dpc_sim' 2>/dev/null; then
  echo "bootstrap: installing dpc and its dependencies into .venv (first time: a few minutes, see the README)" >&2
  .venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip 2>&1 | grep -v "is ignored" >&2 || true
  .venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test]' 2>&1 | grep -v "is ignored" >&2 || true
  .venv/bin/python -c 'import dpc, dpc_sim, dpc_controllers' || { echo "bootstrap: installation failed" >&2; exit 1; }
  echo "$want" > "$stamp"
fi
