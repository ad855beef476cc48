# A2C hyperparameters, keyed by env id; `default` is used for any other env.
# Starting point: rl-baselines3-zoo's A2C MuJoCo settings (4 envs, 8-step rollouts,
# normalised observations and rewards, linear learning-rate decay).

default: &a2c-default
  n_timesteps: !!float 2e5
  n_envs: 4
  policy: MlpPolicy
  normalize: true
  n_steps: 8
  gae_lambda: 0.9
  gamma: 0.98
  vf_coef: 0.4
  ent_coef: 0.0
  max_grad_norm: 0.5
  learning_rate: lin_7e-4
  normalize_advantage: false
  policy_kwargs: {log_std_init: -2.0, ortho_init: false}

# Tuned by `smc-zoo tune --algo a2c --env SMC/ArmDynamics-v0` on 2026-12-14: best of 8 trials (trial 6, learning-curve score -176.33, 20000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/ArmDynamics-v0:
  <<: *a2c-default
  ent_coef: 0.002109153542745259
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: lin_0.000126
  n_steps: 16
  policy_kwargs: {log_std_init: -1.581000640246165, net_arch: {pi: [64, 64], vf: [64, 64]}, ortho_init: false}
  vf_coef: 0.4267122227029524

# Tuned by `smc-zoo tune --algo a2c --env SMC/BallBalance-v0` on 2026-12-15: best of 16 trials (trial 11, learning-curve score 115.59, 20000 steps per trial;
# the first 8, the script's default, found no better than 23.39); the keys it changed come last
# (`TRIALS=16 scripts/tune_baselines.sh` reproduces the search).
SMC/BallBalance-v0:
  <<: *a2c-default
  n_timesteps: !!float 3e5
  ent_coef: 9.152160351517803e-08
  gae_lambda: 0.8
  gamma: 0.99
  learning_rate: lin_0.000756
  n_steps: 32
  policy_kwargs: {log_std_init: -0.25742341505502897, net_arch: {pi: [256, 256], vf: [256, 256]}, ortho_init: false}
  vf_coef: 0.6752976654684996

# Tuned by `smc-zoo tune --algo a2c --env SMC/ArmDynamicsBandit-v0` on 2026-12-14: best of 6 trials (trial 3, learning-curve score -0.49, 4000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/ArmDynamicsBandit-v0: &a2c-bandit
  <<: *a2c-default
  n_timesteps: !!float 2e4
  normalize: {norm_obs: true, norm_reward: false}
  ent_coef: 2.927881880543106e-07
  gae_lambda: 0.95
  gamma: 0.98
  learning_rate: lin_0.000488
  n_steps: 32
  policy_kwargs: {log_std_init: -1.6820608327089606, net_arch: {pi: [256, 256], vf: [256, 256]}, ortho_init: false}
  vf_coef: 0.27768102063444905

# Tuned by `smc-zoo tune --algo a2c --env SMC/BallBalanceBandit-v0` on 2026-12-15: best of 6 trials (trial 2, learning-curve score -0.37, 4000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/BallBalanceBandit-v0:
  <<: *a2c-bandit
  ent_coef: 0.00015338651335458604
  gae_lambda: 0.9
  learning_rate: lin_0.000442
  policy_kwargs: {log_std_init: -1.8795490567414603, net_arch: {pi: [256, 256], vf: [256, 256]}, ortho_init: false}
  vf_coef: 0.6561574163343038

# The camera tasks (added 2026-12-17): the defaults, not tuned yet. GazeForwardModel's default
# observation is its image, which an MlpPolicy cannot take: its entries observe the features
# (the target's pixel position and visibility, the head angles). HandEyeReach observes
# features by default.
SMC/GazeForwardModel-v0:
  <<: *a2c-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: features}

SMC/HandEyeReach-v0:
  <<: *a2c-default
  n_timesteps: !!float 5e4

SMC/GazeForwardModelBandit-v0:
  <<: *a2c-bandit
  n_timesteps: !!float 5e3
  env_kwargs: {obs_mode: features}

SMC/HandEyeReachBandit-v0:
  <<: *a2c-bandit

# Throw (added 2026-12-17): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, ball, the target bin).
SMC/Throw-v0:
  <<: *a2c-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/ThrowBandit-v0:
  <<: *a2c-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}

# Screw (added 2026-12-18): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, the cap's top, the grip point, the turns).
SMC/Screw-v0:
  <<: *a2c-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/ScrewBandit-v0:
  <<: *a2c-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}

# Pour (added 2026-12-18): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, bottle, mug, particle fractions).
SMC/Pour-v0:
  <<: *a2c-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/PourBandit-v0:
  <<: *a2c-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}
