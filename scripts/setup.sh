#!/usr/bin/env bash
# Sets up octofuse on a Debian/Ubuntu machine, from the repository root:
#   bash scripts/setup.sh
# 1. apt: Python 3 with venv, pip and headers, Debian's OctoMap (headers, library, tools), a
#    C++ compiler, CMake, the libraries Open3D needs to import, and liblzf (the tests' reference
#    LZF encoder for PCD files) (as root, or with sudo; nothing is asked of apt when all are
#    installed already).
# 2. pip: builds octofuse with every extra and the test tools ".[all,test]" into the virtual
#    environment .venv of the checkout, or into the active one when VIRTUAL_ENV is set.
#    Nothing is rebuilt when the sources, pyproject.toml and the Python are unchanged.
# Afterwards: .venv/bin/octofuse demo, .venv/bin/python3 -m pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD

say() { echo "setup: $*"; }
die() { echo "setup: error: $*" >&2; exit 1; }

# -- 1. Debian packages ---------------------------------------------------------------------
PACKAGES="python3 python3-venv python3-pip python3-dev liboctomap-dev libdynamicedt3d-dev octomap-tools g++ make
  cmake libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 libgomp1 liblzf1"
command -v dpkg-query >/dev/null || die "no dpkg-query: this script sets up Debian or Ubuntu"
missing=""
for p in $PACKAGES; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || die "needs root (or sudo) to install:$missing"
    SUDO=sudo
  fi
  say "installing Debian packages:$missing"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $missing >/dev/null
fi

# -- 2. the virtual environment and the package ----------------------------------------------
if [ -n "${VIRTUAL_ENV:-}" ]; then
  VENV=$VIRTUAL_ENV
  [ -x "$VENV/bin/python3" ] || die "VIRTUAL_ENV=$VENV has no bin/python3"
else
  VENV=$ROOT/.venv
  if ! "$VENV/bin/python3" -c "import sys" 2>/dev/null; then  # absent, or its Python is gone
    rm -rf "$VENV"
    say "creating the virtual environment $VENV"
    python3 -m venv "$VENV"
  fi
fi
PY=$VENV/bin/python3
EXTRAS="all,test"

# The stamp: what was built (sources, build files, extras, the Python) when it last succeeded.
stamp_of() {
  {
    find cpp python CMakeLists.txt pyproject.toml -type f \
      ! -path "*/__pycache__/*" ! -name "*.pyc" -print0 | LC_ALL=C sort -z | xargs -0 sha256sum
    echo "extras $EXTRAS"
    "$PY" -c "import sys; print(sys.executable, sys.version)"
  } | sha256sum | cut -d" " -f1
}
STAMP_FILE=$VENV/.octofuse-setup-stamp
stamp=$(stamp_of)
if [ -f "$STAMP_FILE" ] && [ "$(cat "$STAMP_FILE")" = "$stamp" ] \
    && "$PY" -c "import octofuse._core" 2>/dev/null; then
  say "octofuse is up to date in $VENV"
  exit 0
fi
say "building octofuse[$EXTRAS] into $VENV (the first time downloads Open3D and friends)"
rm -f "$STAMP_FILE"
"$PY" -m pip install -q --disable-pip-version-check ".[$EXTRAS]"
echo "$stamp" > "$STAMP_FILE"
say "done: $VENV/bin/octofuse, $VENV/bin/python3 -m pytest"
