#!/usr/bin/env bash
# Set-up for a fresh Debian/Ubuntu machine with Rust and Python 3.10+: system packages, .venv/,
# and the riplmi package built into it (which puts `riplmi` on .venv/bin). Safe to re-run: each
# step is skipped when already done.
set -euo pipefail
cd "$(dirname "$0")/.."

say() { printf 'setup: %s\n' "$*" >&2; }

# system packages: OpenBLAS (clarabel's PSD cone), pkg-config, the venv module, and a Vulkan
# loader with a driver for the Rerun viewer to render headlessly (the rendering tests; Mesa's
# software driver where there is no GPU)
need=()
{ ldconfig -p 2>/dev/null || true; } | grep 'libvulkan\.so\.1' >/dev/null || need+=(libvulkan1)
compgen -G '/usr/share/vulkan/icd.d/*.json' >/dev/null || compgen -G '/etc/vulkan/icd.d/*.json' >/dev/null \
  || need+=(mesa-vulkan-drivers)
pkg-config --exists openblas 2>/dev/null || [ -e /usr/lib/x86_64-linux-gnu/libopenblas.so ] || need+=(libopenblas-dev)
command -v pkg-config >/dev/null || need+=(pkg-config)
python3 -c 'import venv, ensurepip' 2>/dev/null || need+=(python3-venv)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then apt=(apt-get); elif command -v sudo >/dev/null; then apt=(sudo apt-get); else apt=(); fi
  if [ ${#apt[@]} -eq 0 ] || ! command -v apt-get >/dev/null; then
    say "missing system packages: ${need[*]}; install them (e.g. 'sudo apt-get install ${need[*]}') and re-run"
    exit 1
  fi
  say "installing ${need[*]} with apt-get"
  if ! { "${apt[@]}" update -qq && DEBIAN_FRONTEND=noninteractive "${apt[@]}" install -y -qq "${need[@]}"; } >&2; then
    say "apt-get could not install ${need[*]}; install them by hand and re-run"
    exit 1
  fi
fi

command -v cargo >/dev/null || { say "cargo not found: install Rust (rustup) first"; exit 1; }
python3 -c 'import sys; sys.exit(sys.version_info < (3, 10))' || { say "Python 3.10+ needed, found $(python3 -V)"; exit 1; }

# the virtual environment and the Python dependencies (re-installed when pyproject.toml changes)
[ -x .venv/bin/python ] || { say "creating .venv"; python3 -m venv .venv; }
stamp=.venv/.riplmi-deps
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  say "installing Python dependencies into .venv"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q "maturin>=1.5,<2" patchelf
  echo "$want" > "$stamp"
fi

# build the extension module (release) and install the package into .venv, unless nothing it is
# built from changed since the last build (the Python sources are installed editable: they need
# no build)
build_stamp=.venv/.riplmi-build
want_build=$( { printf '%s\n' Cargo.toml Cargo.lock build.rs pyproject.toml; find src -type f | LC_ALL=C sort; } \
  | while read -r f; do printf '%s\0' "$f"; cat "$f"; done | sha256sum | cut -d' ' -f1)
if [ "$(cat "$build_stamp" 2>/dev/null)" = "$want_build" ] && .venv/bin/python -c 'import riplmi._native' 2>/dev/null; then
  say "riplmi is up to date (nothing to build)"
  exit 0
fi
say "building riplmi (cargo, release; the first build takes a few minutes; log in .venv/build.log)"
# (maturin installs the package's dependencies and its `test` and `docs` extras: pytest, cvxpy,
# ray, ..., and mkdocs with its theme and the API reference's plugin, which the tests build)
if ! VIRTUAL_ENV="$PWD/.venv" PATH="$PWD/.venv/bin:$PATH" .venv/bin/maturin develop --release --quiet --extras test,docs > .venv/build.log 2>&1; then
  tail -n 40 .venv/build.log >&2
  say "the build failed; the whole log is .venv/build.log"
  exit 1
fi
echo "$want_build" > "$build_stamp"
