# Sourced by the tools/*.sh scripts: finds interpreters and creates the per-Blender venvs.
# Each supported Blender has a venv .venv/blender-X.Y made from requirements/blender-X.Y.txt,
# (re)built when the requirements file changes.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# "4.2" -> python3.11, "5.3" -> python3.13
python_for() {
  case "$1" in
    4.2) echo 3.11 ;;
    5.3) echo 3.13 ;;
    *) echo "unknown Blender version $1" >&2; return 1 ;;
  esac
}

find_python() {  # find_python 3.11 -> path of a working interpreter, or nothing
  local want="$1" cand
  # pyenv shims exist for versions that are not active and fail when run: try each candidate.
  for cand in "${PYENV_ROOT:-$HOME/.pyenv}"/versions/"$want".*/bin/python"$want" \
              "$(command -v "python$want" 2>/dev/null || true)"; do
    if [ -n "$cand" ] && [ -x "$cand" ] && "$cand" -c 'import sys' >/dev/null 2>&1; then
      echo "$cand"; return 0
    fi
  done
  return 0
}

ensure_venv() {  # ensure_venv 4.2 -> prints the venv's python, builds the venv if needed
  local blender="$1" py req venv stamp
  py="$(find_python "$(python_for "$blender")")"
  [ -n "$py" ] || return 1
  req="$ROOT/requirements/blender-$blender.txt"
  venv="$ROOT/.venv/blender-$blender"
  stamp="$venv/.requirements"
  if [ ! -x "$venv/bin/python" ] || ! cmp -s "$req" "$stamp"; then
    echo "setting up $venv (Python $("$py" -c 'import sys; print(sys.version.split()[0])'))" >&2
    rm -rf "$venv"
    "$py" -m venv "$venv" >&2 || return 1
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2 \
      || { rm -rf "$venv"; return 1; }
    cp "$req" "$stamp"
  fi
  echo "$venv/bin/python"
}
