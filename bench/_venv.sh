#!/usr/bin/env bash
# Sourced by bench/setup_sb3.sh and bench/setup_sbx.sh: one function that makes a peer's venv.
#
#   peer_venv NAME CHECK PACKAGE...
#
# creates bench/NAME (idempotent: returns at once when its python already runs CHECK), installs the
# pinned CPU wheel of torch FIRST (an unpinned torch pulled in by stable-baselines3 would resolve to a
# multi-GB CUDA build), then PACKAGE..., then prints the versions of what CHECK imports.
# Every contender steps the same simulator: the peers get pyproject.toml's MuJoCo requirement, read from it
# here (one copy of the pin). Without it a new MuJoCo release reaches the peers first (4.2.0 on 2026-12-21).
MUJOCO_PIN="$("${PYTHON:-python3}" - "$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/pyproject.toml" <<'PY'
import re, sys, tomllib
deps = tomllib.load(open(sys.argv[1], "rb"))["project"]["dependencies"]
print(next(d for d in deps if re.match(r"mujoco\b", d)))
PY
)" || { echo "bench/_venv.sh: cannot read the mujoco requirement from pyproject.toml" >&2; return 1; }

peer_venv() {
    local name="$1" check="$2"
    shift 2
    local here venv python versions
    here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
    venv="$here/$name"
    python="${PYTHON:-python3}"
    # "import a, b as c" -> the modules a and b, each with its __version__
    versions="import importlib; print(' '.join(m + ' ' + getattr(importlib.import_module(m), '__version__', '?') for m in '${check#import }'.replace(' ', '').split(',')))"
    if [[ -x "$venv/bin/python" ]] && "$venv/bin/python" -c "$check" 2>/dev/null; then
        "$venv/bin/pip" install --quiet "$MUJOCO_PIN"  # a no-op when it holds; moves an older venv onto the pin
        echo "bench/$name already set up: $("$venv/bin/python" -c "$versions")"
        return 0
    fi
    if [[ ! -x "$venv/bin/python" ]]; then
        "$python" -m venv "$venv"
    fi
    "$venv/bin/pip" install --quiet --upgrade pip
    "$venv/bin/pip" install torch==2.13.0
    "$venv/bin/pip" install "$@" "$MUJOCO_PIN"
    "$venv/bin/python" -c "$versions"
}
