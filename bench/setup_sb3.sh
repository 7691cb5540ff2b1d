#!/usr/bin/env bash
# Create bench/.venv-sb3: a separate venv with Stable-Baselines3 (torch, CPU) for the throughput
# benchmark. Idempotent: does nothing when the venv already imports torch, sb3 and gymnasium[mujoco].
#
# torch is installed FIRST and pinned (2.13.0, a local CPU wheel): an unpinned torch pulled in by
# stable-baselines3 would resolve to a multi-GB CUDA build.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv-sb3"
python="${PYTHON:-python3}"

if [[ -x "$venv/bin/python" ]] && "$venv/bin/python" -c "import torch, stable_baselines3, gymnasium, mujoco" 2>/dev/null; then
    echo "bench/.venv-sb3 already set up: $("$venv/bin/python" -c 'import torch, stable_baselines3 as s; print("torch", torch.__version__, "sb3", s.__version__)')"
    exit 0
fi

if [[ ! -x "$venv/bin/python" ]]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --upgrade pip
"$venv/bin/pip" install torch==2.13.0
"$venv/bin/pip" install stable-baselines3 "gymnasium[mujoco]"
"$venv/bin/python" -c "import torch, stable_baselines3 as s, gymnasium as g, mujoco; print('torch', torch.__version__, 'sb3', s.__version__, 'gymnasium', g.__version__, 'mujoco', mujoco.__version__)"
