#!/usr/bin/env bash
# Set up everything Lightspeed needs, then run one job:
#
#   ./bootstrap.sh demo [lightspeed demo options]   build + render the demo shot
#   ./bootstrap.sh test [pytest options]            run the test suite
#
# On a fresh Debian machine it installs the missing system packages (Python's
# venv support, Mesa's EGL/GL for moderngl) with apt-get when run as root, or
# names them and stops otherwise (the test job adds Xvfb and Qt's xcb
# libraries); then it creates ./.venv and installs the project into it.
# Re-running skips whatever is already in place.
set -euo pipefail
cd "$(dirname "$0")"

job="${1:-}"
[ $# -gt 0 ] && shift
case "$job" in
    demo|test) ;;
    *) echo "usage: ./bootstrap.sh demo|test [options]" >&2; exit 2 ;;
esac

# --- system packages -------------------------------------------------------
# python3-venv: ensurepip for the virtual environment.
# libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri: EGL + Mesa llvmpipe for moderngl.
system_packages=(python3 python3-venv libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)
# The test job also drives the light editor (PySide6) under Xvfb: the X
# server, GLX from Mesa, and the xcb libraries Qt's platform plugin loads.
if [ "$job" = test ]; then
    system_packages+=(xvfb xauth libglx-mesa0 libxkbcommon0 libxkbcommon-x11-0 libxcb-cursor0
                      libxcb-icccm4 libxcb-image0 libxcb-keysyms1 libxcb-randr0
                      libxcb-render-util0 libxcb-shape0 libxcb-xfixes0 libxcb-xinerama0
                      libfontconfig1 libdbus-1-3)
fi
missing=()
if command -v dpkg-query >/dev/null 2>&1; then
    for pkg in "${system_packages[@]}"; do
        dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" \
            || missing+=("$pkg")
    done
fi
# A Python that already has venv (e.g. a pyenv build) needs no Debian python.
if command -v python3 >/dev/null 2>&1 && python3 -c "import ensurepip, venv" 2>/dev/null; then
    filtered=()
    for pkg in "${missing[@]+"${missing[@]}"}"; do
        case "$pkg" in python3|python3-venv) ;; *) filtered+=("$pkg") ;; esac
    done
    missing=("${filtered[@]+"${filtered[@]}"}")
fi
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "bootstrap: installing system packages: ${missing[*]}"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq
        apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    else
        echo "bootstrap: missing system packages: ${missing[*]}" >&2
        echo "bootstrap: install them as root: apt-get install ${missing[*]}" >&2
        exit 1
    fi
fi

# --- virtual environment ----------------------------------------------------
venv=.venv
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import sys" 2>/dev/null; then
    echo "bootstrap: creating $venv"
    rm -rf "$venv"
    python3 -m venv "$venv"
fi
stamp="$venv/.lightspeed-installed"
wanted="$(sha256sum pyproject.toml | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$wanted" ]; then
    echo "bootstrap: installing Python packages into $venv"
    "$venv/bin/python" -m pip install -q --upgrade pip
    "$venv/bin/python" -m pip install -q -e ".[test]"
    echo "$wanted" > "$stamp"
fi

# --- the job ----------------------------------------------------------------
case "$job" in
    demo) exec "$venv/bin/lightspeed" demo "$@" ;;
    test) exec "$venv/bin/python" -m pytest -q "$@" ;;
esac
