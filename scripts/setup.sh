#!/usr/bin/env bash
# Installs everything octofuse needs on a Debian machine (run as root, or with sudo):
# Debian's OctoMap (headers, library, tools) and what Open3D needs to import, then the
# package itself with its test extra.
set -euo pipefail
cd "$(dirname "$0")/.."

SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi
PACKAGES="liboctomap-dev libdynamicedt3d-dev octomap-tools g++ libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 libgomp1"
missing=""
for p in $PACKAGES; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
fi

python3 -m pip install -q --disable-pip-version-check ".[test]"
