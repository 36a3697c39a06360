#!/usr/bin/env bash
# Installs the Debian packages the engine, its tests and the PyTorch reference need.
# Safe to re-run: installs only what is missing. Needs root (apt-get).
# Usage: scripts/setup.sh [arm|sanitize|isa]
set -euo pipefail
PKGS=(build-essential cmake pkg-config libopencv-dev nlohmann-json3-dev
      libcli11-dev catch2 ccache
      python3 python3-numpy python3-opencv python3-torch python3-torchvision python3-pil python3-scipy libjemalloc2)
# `setup.sh arm`: instead, the aarch64 cross toolchain and qemu that only scripts/test_arm.sh uses.
ARM_PKGS=(g++-aarch64-linux-gnu libstdc++-12-dev-arm64-cross libgomp1-arm64-cross qemu-user)
# `setup.sh sanitize`: clang with its sanitizer / libFuzzer runtimes and LLVM's OpenMP (Archer)
# that only scripts/test_sanitize.sh and scripts/fuzz.sh use.
SAN_PKGS=(clang libclang-rt-dev libomp-dev)
# `setup.sh isa`: qemu-user, whose x86-64 CPU model (AVX2, no AVX-512) scripts/test_isa_paths.sh uses.
ISA_PKGS=(qemu-user)
if [ "${1:-}" = "arm" ]; then PKGS=("${ARM_PKGS[@]}"); fi
if [ "${1:-}" = "isa" ]; then PKGS=("${ISA_PKGS[@]}"); fi
if [ "${1:-}" = "sanitize" ]; then PKGS=("${SAN_PKGS[@]}"); fi
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "[setup] installing: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
# `setup.sh arm` also unpacks Debian's arm64 OpenCV into /opt/p3d-arm64-sysroot (pro3d/ on ARM).
if [ "${1:-}" = "arm" ]; then bash "$(dirname "$0")/setup_arm_opencv.sh"; fi
