#!/usr/bin/env bash
# Sets up everything facerelight needs on a fresh Debian/Ubuntu machine:
# the Vulkan loader and Mesa's lavapipe (software Vulkan, used when there is
# no GPU), Mesa's EGL and OpenGL (llvmpipe; the peer renderer of
# benches/peer_gl.py and its tests make a surfaceless EGL context), a virtual
# environment in .venv, and the package built from this checkout (release
# build of the Rust core) with its test extras.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
dpkg -s mesa-vulkan-drivers >/dev/null 2>&1 || need_apt+=(mesa-vulkan-drivers)
dpkg -s libvulkan1 >/dev/null 2>&1 || need_apt+=(libvulkan1)
# What moderngl's EGL standalone context loads: libEGL and libGL (glvnd),
# Mesa's EGL vendor library and its swrast (llvmpipe) DRI driver.
for pkg in libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
# Headless Chromium and its driver: the browser tests of the live view
# (tests/test_viewer_browser.py) drive them with Selenium; nothing is downloaded.
for pkg in chromium chromium-driver; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
    echo "== installing ${need_apt[*]}"
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
    echo "== creating .venv"
    python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q "maturin>=1.7,<2"

echo "== building the wheel (release; a few minutes the first time)"
rm -rf dist
.venv/bin/maturin build --release --out dist 2>&1 | grep -E "Built wheel|error|warning: unused" || true
wheel=$(ls dist/facerelight-*.whl)
.venv/bin/python -m pip install -q --force-reinstall --no-deps "$wheel"
.venv/bin/python -m pip install -q "${wheel}[test]"
echo "== installed $(basename "$wheel")"
