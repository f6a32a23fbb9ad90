#!/usr/bin/env bash
# Render the built-in demo scene headless: out/demo.exr (all passes) + out/demo.png.
# Creates the Blender 4.2 environment on first use. Extra arguments go to the CLI
# (e.g. --set integrator=EXACT, --resolution 320x240).
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
PY="$(ensure_venv 4.2 || ensure_venv 5.3)" || { echo "need python3.11 or python3.13" >&2; exit 2; }
mkdir -p "$ROOT/out"
cd "$ROOT"
exec "$PY" -m lightcuts_engine render -o out/demo.exr --overwrite "$@"
