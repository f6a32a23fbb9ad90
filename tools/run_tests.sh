#!/usr/bin/env bash
# Run the test suite on every supported Blender whose Python exists here:
# Blender 4.2 LTS (Python 3.11) and Blender 5.3 (Python 3.13). Environments are created on first
# use. Ruff (lint and format check) runs first. Extra arguments go to pytest. Exit status:
# non-zero if ruff or any run failed, or no test run could run.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
ran=() skipped=() failed=() tested=0
# Lint and format first (ruff, configured in pyproject.toml), with the first venv there is.
if PY="$(ensure_venv 4.2)" || PY="$(ensure_venv 5.3)"; then
  echo "=== ruff (lint, format) ==="
  RUFF="$(dirname "$PY")/ruff"
  if "$RUFF" check . && "$RUFF" format --check .; then ran+=("ruff"); else failed+=("ruff"); fi
fi
for blender in 4.2 5.3; do
  if ! PY="$(ensure_venv "$blender")"; then
    skipped+=("Blender $blender (no python$(python_for "$blender") on this machine)")
    continue
  fi
  echo "=== tests on Blender $blender ($("$PY" -c 'import sys; print("Python", sys.version.split()[0])')) ==="
  if "$PY" -m pytest "$@"; then ran+=("Blender $blender"); tested=1; else failed+=("Blender $blender"); fi
done
echo
echo "=== summary ==="
for r in "${ran[@]+"${ran[@]}"}"; do echo "passed:  $r"; done
for f in "${failed[@]+"${failed[@]}"}"; do echo "FAILED:  $f"; done
for s in "${skipped[@]+"${skipped[@]}"}"; do echo "skipped: $s"; done
[ ${#failed[@]} -eq 0 ] && [ "$tested" -eq 1 ]
