#!/usr/bin/env bash
# Tune every SB3 baseline on every task with `smc-zoo tune` (resumable: rerun to continue).
# The best entries land in logs/tune/ALGO/ENV/best.yml; the ones committed to zoo/hyperparams/
# say in a comment which run found them. Budgets per trial are short (this is a 2-core machine):
# off-policy 5,000 steps, on-policy 20,000 (4 envs), evaluated 5 times on 3 episodes; on the bandit
# ids (one decision per episode) 2,000 and 4,000 decisions, TRIALS_BANDIT trials.
set -euo pipefail
cd "$(dirname "$0")/.."

# study ENV TRIALS OFF_POLICY_STEPS ON_POLICY_STEPS EVAL_EPISODES [extra smc-zoo tune args]
study() {
  local env=$1 trials=$2 off=$3 on=$4 episodes=$5
  shift 5
  for algo in sac td3 ppo a2c; do
    local steps=$off
    [[ $algo == ppo || $algo == a2c ]] && steps=$on
    python -m zoo tune --algo "$algo" --env "$env" --n-trials "$trials" -n "$steps" --eval-freq $((steps / 5)) \
      --eval-episodes "$episodes" --n-startup-trials 4 -f logs "$@"
  done
}

for env in SMC/ArmDynamics-v0 SMC/BallBalance-v0; do
  study "$env" "${TRIALS:-8}" 5000 20000 3 "$@"
done
for env in SMC/ArmDynamicsBandit-v0 SMC/BallBalanceBandit-v0; do
  study "$env" "${TRIALS_BANDIT:-6}" 2000 4000 5 "$@"
done
