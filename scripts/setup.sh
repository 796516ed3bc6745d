#!/usr/bin/env bash
# Installs what h3dkit needs from Debian 12's archive, and nothing else. Idempotent; as root or via sudo.
set -euo pipefail

PACKAGES=(
  cmake g++ make ccache pkg-config
  libeigen3-dev libcli11-dev nlohmann-json3-dev zlib1g-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  liburdfdom-dev libassimp-dev libceres-dev libnlopt-cxx-dev libnlopt-dev
  libopencv-dev
  libmujoco-dev libqhull-dev
  libonnx-dev libprotobuf-dev protobuf-compiler
  libopenmpi-dev openmpi-bin
  python3 python3-dev pybind11-dev python3-numpy python3-onnx python3-opencv
  time
  chromium fonts-dejavu-core
)

missing=()
for p in "${PACKAGES[@]}"; do
  if [ "$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null)" != "install ok installed" ]; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO="sudo -n"; else
    echo "setup: need root (or sudo) to install: ${missing[*]}" >&2; exit 1
  fi
fi
export DEBIAN_FRONTEND=noninteractive
echo "setup: installing ${missing[*]}" >&2
if ! $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null; then
  $SUDO apt-get update -q >/dev/null
  $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null
fi
