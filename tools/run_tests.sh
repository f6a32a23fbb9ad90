#!/usr/bin/env bash
# Run the test suite on every supported Blender whose Python exists here:
# Blender 4.2 LTS (Python 3.11) and Blender 5.3 (Python 3.13). Environments are created on first
# use. Extra arguments go to pytest. Exit status: non-zero if any run failed or none could run.
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$ROOT"
ran=() skipped=() failed=()
for blender in 4.2 5.3; do
  if ! PY="$(ensure_venv "$blender")"; then
    skipped+=("Blender $blender (no python$(python_for "$blender") on this machine)")
    continue
  fi
  echo "=== tests on Blender $blender ($("$PY" -c 'import sys; print("Python", sys.version.split()[0])')) ==="
  if "$PY" -m pytest "$@"; then ran+=("Blender $blender"); else failed+=("Blender $blender"); fi
done
echo
echo "=== summary ==="
for r in "${ran[@]+"${ran[@]}"}"; do echo "passed:  $r"; done
for f in "${failed[@]+"${failed[@]}"}"; do echo "FAILED:  $f"; done
for s in "${skipped[@]+"${skipped[@]}"}"; do echo "skipped: $s"; done
[ ${#failed[@]} -eq 0 ] && [ ${#ran[@]} -gt 0 ]
