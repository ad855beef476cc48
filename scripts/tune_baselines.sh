#!/usr/bin/env bash
# Tune every SB3 baseline on every episodic task with `smc-zoo tune` (resumable: rerun to continue).
# The best entries land in logs/tune/ALGO/ENV/best.yml; the ones committed to zoo/hyperparams/
# say in a comment which run found them. Budgets per trial are short (this is a 2-core machine):
# off-policy 5,000 steps, on-policy 20,000 (4 envs), evaluated 5 times on 3 episodes; on the bandit
# ids (one decision per episode) 2,000 and 4,000 decisions, TRIALS_BANDIT trials.
set -euo pipefail
cd "$(dirname "$0")/.."
TRIALS=${TRIALS:-8}
for env in SMC/ArmDynamics-v0 SMC/BallBalance-v0; do
  for algo in sac td3; do
    python -m zoo tune --algo "$algo" --env "$env" --n-trials "$TRIALS" -n 5000 --eval-freq 1000 --eval-episodes 3 \
      --n-startup-trials 4 -f logs "$@"
  done
  for algo in ppo a2c; do
    python -m zoo tune --algo "$algo" --env "$env" --n-trials "$TRIALS" -n 20000 --eval-freq 4000 --eval-episodes 3 \
      --n-startup-trials 4 -f logs "$@"
  done
done
BANDIT_TRIALS=${TRIALS_BANDIT:-6}
for env in SMC/ArmDynamicsBandit-v0 SMC/BallBalanceBandit-v0; do
  for algo in sac td3; do
    python -m zoo tune --algo "$algo" --env "$env" --n-trials "$BANDIT_TRIALS" -n 2000 --eval-freq 400 --eval-episodes 5 \
      --n-startup-trials 4 -f logs "$@"
  done
  for algo in ppo a2c; do
    python -m zoo tune --algo "$algo" --env "$env" --n-trials "$BANDIT_TRIALS" -n 4000 --eval-freq 800 --eval-episodes 5 \
      --n-startup-trials 4 -f logs "$@"
  done
done
