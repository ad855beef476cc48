# DPPT (smc_agents.dppt.DeepPredictivePolicy) hyperparameters, keyed by bandit env id; `default` for any other.
# Besides the zoo's n_timesteps (the number of bandit trials), every key is a DeepPredictivePolicy
# constructor argument (see docs/agents/dppt.md). DPPT trains on one plain bandit env: n_envs must be 1.
# Pretraining (the expert data set, the VAE, the perception) is not counted in n_timesteps; its data
# set is cached in data_dir (default ~/.cache/smc_gym/datasets) and reused.

default:
  n_timesteps: 180
  env_kwargs: {reward_mode: qualitative}

# Paper E's throwing task from pixels: 180 trials with the qualitative terminal reward (3: in the
# red bin). The settings are the defaults (added 2026-12-18), not tuned: a development run with
# the true state in place of the perception reached 47-71% excellent after 180 trials.
SMC/ThrowBandit-v0:
  n_timesteps: 180
  env_kwargs: {reward_mode: qualitative}
