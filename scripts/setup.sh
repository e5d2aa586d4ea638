#!/usr/bin/env bash
# Installs what is missing on a fresh Debian machine: the Vulkan loader and Mesa
# lavapipe >= 24.3 (SAPIEN needs VK_KHR_external_semaphore_fd; Debian 12's Mesa 22
# lacks it, so take it from bookworm-backports), then a venv with the package.
# Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}

mesa_ok() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  [ -n "$v" ] && dpkg --compare-versions "$v" ge 24.3 && dpkg -s libvulkan1 >/dev/null 2>&1
}

SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
if ! mesa_ok; then
  echo "[setup] installing Vulkan loader and Mesa lavapipe >= 24.3"
  . /etc/os-release
  if [ "${VERSION_CODENAME:-}" = "bookworm" ]; then
    if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
      echo "deb http://deb.debian.org/debian bookworm-backports main" | $SUDO tee /etc/apt/sources.list.d/workbench-backports.list >/dev/null
    fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
  else
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
  fi
  mesa_ok || { echo "setup: mesa-vulkan-drivers >= 24.3 could not be installed" >&2; exit 1; }
fi

# Debian's Chromium drives the browser test of the viser page (Playwright uses it as is;
# `playwright install` would download a browser build, which this project never does).
if [ ! -x /usr/bin/chromium ]; then
  echo "[setup] installing chromium for the browser test"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium >/dev/null
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  python3 -m venv "$VENV"
fi
PY="$VENV/bin/python"
stamp="$VENV/.workbench-installed"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "[setup] installing python packages"
  "$PY" -m pip install -q --upgrade pip
  # The CPU wheel of torch 2.13.0 lies on this machine's disk; a bare `torch`
  # would pull a multi-GB CUDA build. On a CUDA machine set TORCH_SPEC="torch".
  "$PY" -m pip install -q "${TORCH_SPEC:-torch==2.13.0}"
  "$PY" -m pip install -q -e ".[dev]"
  touch "$stamp"
fi
echo "[setup] ready: $VENV"
