#!/usr/bin/env bash
# Debian 12's arm64 OpenCV (core, imgproc, imgcodecs, videoio: what pro3d/ links) and its library
# closure, unpacked into a sysroot folder for the aarch64 cross build of pro3d/ (docs/arm.md
# "pro3d/ on ARM"). Run by `scripts/setup.sh arm`; safe to re-run: does nothing when the sysroot
# holds the packages already.
#
# Why a folder and not `apt-get install libopencv-*-dev:arm64`: multiarch needs every shared
# ("Multi-Arch: same") package at one version for amd64 and arm64, the archive has only the newest
# arm64 builds, and on a host whose amd64 packages are older that install upgrades ~90 amd64
# packages (libc6 among them) and removes ~27 (libopencv-dev, python3-torch, ...). Here apt only
# resolves and downloads (`apt-get install -s`, `apt-get download`, ordinary client use);
# `dpkg-deb -x` unpacks into the folder; the host's dpkg state is untouched.
# Usage: scripts/setup_arm_opencv.sh [SYSROOT]   (default /opt/p3d-arm64-sysroot)
set -euo pipefail
ROOT=${1:-/opt/p3d-arm64-sysroot}
WANT=(libopencv-core-dev:arm64 libopencv-imgproc-dev:arm64 libopencv-imgcodecs-dev:arm64 libopencv-videoio-dev:arm64)
STAMP=$ROOT/.p3d-sysroot
if [ -f "$STAMP" ] && [ "$(head -1 "$STAMP")" = "${WANT[*]}" ]; then
  exit 0
fi
SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
t0=$(date +%s)
# apt knows arm64 packages only with the foreign architecture added (adds package lists, installs nothing).
if ! dpkg --print-foreign-architectures | grep -qx arm64; then
  $SUDO dpkg --add-architecture arm64
fi
$SUDO apt-get update -qq
# The closure apt would install (only arm64 packages: the amd64 side is not wanted here).
mapfile -t pkgs < <(apt-get install -s --no-install-recommends "${WANT[@]}" 2>/dev/null |
                    awk '$1 == "Inst" && $2 ~ /:arm64$/ {print $2}')
[ ${#pkgs[@]} -gt 0 ] || { echo "[setup] arm64 OpenCV: apt resolved no packages" >&2; exit 1; }
tmp=$(mktemp -d)
chown _apt "$tmp" 2>/dev/null || chmod 777 "$tmp"  # apt downloads as the _apt user
trap 'rm -rf "$tmp"' EXIT
echo "[setup] arm64 OpenCV sysroot $ROOT: downloading ${#pkgs[@]} packages"
(cd "$tmp" && apt-get download -qq "${pkgs[@]}" >/dev/null)
mb=$(du -sm "$tmp" | cut -f1)
$SUDO rm -rf "$ROOT.partial"
$SUDO mkdir -p "$ROOT.partial"
for f in "$tmp"/*.deb; do $SUDO dpkg-deb -x "$f" "$ROOT.partial"; done
$SUDO rm -rf "$ROOT.partial/usr/share/doc" "$ROOT.partial/usr/share/man" "$ROOT.partial/usr/share/locale"
# What update-alternatives would have linked (maintainer scripts do not run here): libblas.so.3, liblapack.so.3.
lib=$ROOT.partial/usr/lib/aarch64-linux-gnu
for d in blas lapack; do
  for s in "$lib/$d"/lib*.so.3; do [ -e "$s" ] && $SUDO ln -sf "$d/$(basename "$s")" "$lib/$(basename "$s")"; done
done
printf '%s\n%s packages, %s MB of .deb, %s s\n' "${WANT[*]}" "${#pkgs[@]}" "$mb" "$(($(date +%s) - t0))" |
  $SUDO tee "$ROOT.partial/.p3d-sysroot" >/dev/null
$SUDO rm -rf "$ROOT"
$SUDO mv "$ROOT.partial" "$ROOT"
echo "[setup] arm64 OpenCV sysroot: $(tail -1 "$STAMP"), $(du -sm "$ROOT" | cut -f1) MB unpacked"
