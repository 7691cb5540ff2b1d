#!/usr/bin/env bash
# Continue issue 18's pre-registered studies (experiments/PREREGISTRATION.md) from the repository root; every step
# resumes where it stopped, so the script can be rerun after an interruption. PY: the Python to use.
#   PY=.venv/bin/python nohup nice -n 19 bash experiments/continue_confirmations.sh > runs/continue_confirmations.log 2>&1 &
set -euo pipefail
PY=${PY:-.venv/bin/python}
export PYTHONPATH=.${PYTHONPATH:+:$PYTHONPATH}
PREREG=5235e8a   # the commit that pre-registered the confirmations
PLACEBO=5cb8d3d  # the commit that pre-registered the placebo
PLACEBO2=${PLACEBO2:-8aaeab1}  # the commit that pre-registered the second placebo
W=${WORKERS:-2}

# 1. HalfCheetah 1M confirmation (seeds 10-19); compare.py rewrites its REPORT, rule_report.py adds the rule's section
$PY experiments/compare.py --spec experiments/confirm_halfcheetah_1m.toml --group-by algo \
    --out results/confirm_halfcheetah_1m --sweep-dir runs/sweeps/confirm-halfcheetah-1m --workers "$W" \
    --title "Confirmation: PPO vs PC-PPO on HalfCheetah-v5, 1M steps, seeds 10-19"
$PY experiments/rule_report.py --dir results/confirm_halfcheetah_1m --a pc-ppo --b ppo --seeds 10-19 \
    --spec-commit "$PREREG"

# 2. The placebo (pairs with the confirmation's PPO and PC-PPO runs)
$PY experiments/compare.py --spec experiments/placebo_halfcheetah.toml --group-by proximity.statistic \
    --reference results/confirm_halfcheetah_1m:ppo,pc-ppo --out results/placebo_halfcheetah \
    --sweep-dir runs/sweeps/placebo-halfcheetah --workers "$W" \
    --title "Placebo: PPO, PC-PPO and the log-std contrast penalty on HalfCheetah-v5, seeds 10-19"
$PY experiments/placebo_report.py --dir results/placebo_halfcheetah --seeds 10-19 --spec-commit "$PLACEBO"
$PY experiments/compare.py --spec experiments/placebo_drift_halfcheetah.toml --group-by proximity.distance \
    --reference results/confirm_halfcheetah_1m:ppo,pc-ppo --out results/placebo_drift_halfcheetah \
    --sweep-dir runs/sweeps/placebo-drift-halfcheetah --workers "$W" \
    --title "Persistent placebo: PPO, PC-PPO and a constant log-std push on HalfCheetah-v5, seeds 10-19"
$PY experiments/rule_report.py --dir results/placebo_drift_halfcheetah --a pc-ppo --b linear_drift --seeds 10-19 \
    --spec-commit "$PLACEBO2"
$PY experiments/rule_report.py --dir results/placebo_drift_halfcheetah --a linear_drift --b ppo --seeds 10-19 \
    --no-append

# 3. The Hopper cell confirmation, then HalfCheetah 3M
$PY experiments/compare.py --spec experiments/confirm_hopper_cell.toml --group-by algo \
    --out results/confirm_hopper_cell --sweep-dir runs/sweeps/confirm-hopper-cell --workers "$W" \
    --title "Confirmation: Hopper-v5, lr 1e-3, log-std -1: PPO vs PC-PPO, seeds 10-19"
$PY experiments/rule_report.py --dir results/confirm_hopper_cell --a pc-ppo --b ppo --seeds 10-19 \
    --spec-commit "$PREREG"
$PY experiments/compare.py --spec experiments/confirm_halfcheetah_3m.toml --group-by algo \
    --out results/confirm_halfcheetah_3m --sweep-dir runs/sweeps/confirm-halfcheetah-3m --workers "$W" \
    --title "Confirmation: PPO vs PC-PPO on HalfCheetah-v5, 3M steps, seeds 10-19"
$PY experiments/rule_report.py --dir results/confirm_halfcheetah_3m --a pc-ppo --b ppo --seeds 10-19 \
    --spec-commit "$PREREG"

# 4. Every claim again (the finished studies get their rows), and the figures
$PY experiments/verdicts.py
$PY experiments/figures.py
