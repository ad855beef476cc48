# DPPT (smc_agents.dppt.DeepPredictivePolicy) hyperparameters, keyed by bandit env id; `default` for any other.
# Besides the zoo's n_timesteps (the number of bandit trials), every key is a DeepPredictivePolicy
# constructor argument (see docs/agents/dppt.md). DPPT trains on one plain bandit env: n_envs must be 1.
# Pretraining (the expert data set, the VAE, the perception) is not counted in n_timesteps; its data
# set is cached in data_dir (default ~/.cache/smc_gym/datasets) and reused.

default:
  n_timesteps: 180
  env_kwargs: {reward_mode: qualitative}

# Paper E's throwing task from pixels: 180 trials with the qualitative terminal reward (3: in the
# red bin). The settings are the defaults, not tuned by smc-zoo tune: the policy search
# (contextual REPS with its leave-one-out baseline, epsilon 2, a quadratic head, the spread from 1
# to 0.1 over 180 trials of progress) was chosen on development seeds (2026-12-18 to 2026-12-24);
# docs/benchmarks.md has the measured rates over 24 runs (search seeds on three pretrainings).
SMC/ThrowBandit-v0:
  n_timesteps: 180
  env_kwargs: {reward_mode: qualitative}

# Reaching a visual target (the second task of issue 13) from the head camera's image: 50 x 4 joint
# increments a trial. The defaults, not tuned; the expert data come from HandEyeReachExpert.
SMC/HandEyeReachBandit-v0:
  n_timesteps: 180
  env_kwargs: {reward_mode: qualitative, obs_mode: pixels}

# Paper F's pouring task from pixels, for the comparison with EM guided RL (benchmarks/em_compare.py):
# the same 2,000 expert pours and 300 trials on the training mugs as em_grl's entry, the search's
# spread decaying over those 300 trials. Not tuned. Reward-weighted regression, the default when
# benchmarks/em_compare.py measured it (before 2026-12-22).
SMC/PourBandit-v0:
  n_timesteps: 300
  search: rwr
  env_kwargs: {reward_mode: qualitative, mugs: train}
  n_trajectories: 2000
  std_decay_trials: 300
  std_schedule: trials  # as measured (the default before 2026-12-24; "progress" is not measured on Pour)

# Screwing a cap from pixels, for the comparison with EM guided RL (benchmarks/em_compare.py): the
# same pretraining (5,000 expert screws, 2,000 labeled images) and 300 trials as em_grl's entry, the
# search's spread decaying over those 300 trials. Not tuned; the default search (contextual REPS).
SMC/ScrewBandit-v0:
  n_timesteps: 300
  env_kwargs: {reward_mode: qualitative}
  std_decay_trials: 300
  std_schedule: trials  # as measured (the default before 2026-12-24; "progress" is not measured on Screw)
