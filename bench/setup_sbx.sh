#!/usr/bin/env bash
# Create bench/.venv-sbx: a separate venv with SBX (sbx-rl: Stable-Baselines3 in JAX) for the
# throughput and time-to-return benchmarks. Idempotent: does nothing when the venv already imports
# sbx, jax and gymnasium[mujoco].
#
# sbx-rl depends on stable-baselines3, which depends on torch: torch is installed first and pinned
# (the CPU wheel, see bench/_venv.sh), so that pip does not resolve a multi-GB CUDA build. SBX itself
# runs on JAX (CPU jaxlib); torch is only imported by SB3's common code.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
peer_venv .venv-sbx "import sbx, jax, flax, optax, gymnasium, mujoco, stable_baselines3" \
    "sbx-rl==0.28.0" "gymnasium[mujoco]"
