#!/usr/bin/env bash
# Create bench/.venv-sb3: a separate venv with Stable-Baselines3 (torch, CPU) for the throughput
# benchmark. Idempotent: does nothing when the venv already imports torch, sb3 and gymnasium[mujoco].
# torch is installed first and pinned (2.13.0, a local CPU wheel): see bench/_venv.sh.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
peer_venv .venv-sb3 "import torch, stable_baselines3, gymnasium, mujoco" stable-baselines3 "gymnasium[mujoco]"
