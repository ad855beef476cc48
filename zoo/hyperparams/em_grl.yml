# EM guided RL (smc_agents.em_guided_rl.EMGuidedRL) hyperparameters, keyed by bandit env id; `default` for any other.
# Besides the zoo's n_timesteps (the number of bandit trials), every key is an EMGuidedRL constructor
# argument (see docs/agents/em_guided_rl.md). It trains on one plain bandit env from pixels: n_envs must be 1.
# Pretraining (the expert data set with labeled images, the VAE, the perception) is not counted in
# n_timesteps; its data set is cached in data_dir (default ~/.cache/smc_gym/datasets) and reused.

default:
  n_timesteps: 300
  env_kwargs: {reward_mode: qualitative}

# Paper F's pouring task: trained on the four training mugs (mugs="train"), evaluated on the two
# held-out ones with `smc-zoo evaluate --env-kwargs mugs:test`. The E-step raises p(good or better):
# target_category 2. 2,000 expert pours make the data set (a pour costs about 0.6 s to simulate).
SMC/PourBandit-v0:
  n_timesteps: 300
  env_kwargs: {reward_mode: qualitative, mugs: train}
  n_trajectories: 2000
  target_category: 2

# Screwing a cap from pixels: the E-step raises p(seated), the best category. The best latent is
# quadratic in the cap's place, so the reward model's score has coefficients quadratic in the state
# (reward_state_degree 2; on a development run 28% seated after 300 trials against 14% with 1).
SMC/ScrewBandit-v0:
  n_timesteps: 300
  env_kwargs: {reward_mode: qualitative}
  reward_state_degree: 2
