# PPO hyperparameters, keyed by env id; `default` is used for any other env.
# Starting point: rl-baselines3-zoo's PPO MuJoCo settings (normalised observations and
# rewards, Tanh 64x64 networks, linear learning-rate decay), with shorter rollouts.

default: &ppo-default
  n_timesteps: !!float 2e5
  n_envs: 4
  policy: MlpPolicy
  normalize: true
  n_steps: 512
  batch_size: 64
  gae_lambda: 0.95
  gamma: 0.98
  n_epochs: 10
  ent_coef: 0.0
  learning_rate: lin_3e-4
  clip_range: 0.2
  policy_kwargs: {log_std_init: -1.0, ortho_init: false, activation_fn: nn.Tanh, net_arch: {pi: [64, 64], vf: [64, 64]}}

# Tuned by `smc-zoo tune --algo ppo --env SMC/ArmDynamics-v0` on 2026-12-14: best of 8 trials (trial 0, learning-curve score -115.28, 20000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/ArmDynamics-v0:
  <<: *ppo-default
  ent_coef: 0.006053082080079027
  learning_rate: lin_0.00208
  n_steps: 256
  policy_kwargs: {activation_fn: nn.Tanh, log_std_init: -1.2331169623484446, net_arch: {pi: [64, 64], vf: [64, 64]}, ortho_init: false}

# Tuned by `smc-zoo tune --algo ppo --env SMC/BallBalance-v0` on 2026-12-15: best of 8 trials (trial 5, learning-curve score 203.22, 20000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/BallBalance-v0:
  <<: *ppo-default
  n_timesteps: !!float 3e5
  batch_size: 32
  ent_coef: 1.181778135521039e-05
  gae_lambda: 0.98
  learning_rate: lin_0.00143
  n_steps: 256
  policy_kwargs: {activation_fn: nn.Tanh, log_std_init: -0.21015583038158803, net_arch: {pi: [64, 64], vf: [64, 64]}, ortho_init: false}

# One decision per episode: short rollouts, no bootstrapping.
# Tuned by `smc-zoo tune --algo ppo --env SMC/ArmDynamicsBandit-v0` on 2026-12-14: best of 6 trials (trial 1, learning-curve score -0.56, 4000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/ArmDynamicsBandit-v0: &ppo-bandit
  <<: *ppo-default
  n_timesteps: !!float 2e4
  batch_size: 64
  normalize: {norm_obs: true, norm_reward: false}
  clip_range: 0.3
  ent_coef: 2.5739712587324903e-05
  gae_lambda: 0.98
  gamma: 0.99
  learning_rate: lin_0.000472
  n_steps: 256
  policy_kwargs: {activation_fn: nn.Tanh, log_std_init: -1.9624203991272897, net_arch: {pi: [64, 64], vf: [64, 64]}, ortho_init: false}

# Tuned by `smc-zoo tune --algo ppo --env SMC/BallBalanceBandit-v0` on 2026-12-15: best of 6 trials (trial 3, learning-curve score -0.45, 4000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/BallBalanceBandit-v0:
  <<: *ppo-bandit
  batch_size: 128
  clip_range: 0.2
  ent_coef: 0.00014283436757818837
  gamma: 0.98
  learning_rate: lin_0.000124
  n_epochs: 20
  n_steps: 512
  policy_kwargs: {activation_fn: nn.Tanh, log_std_init: -0.8667970915868497, net_arch: {pi: [256, 256], vf: [256, 256]}, ortho_init: false}

# The camera tasks (added 2026-12-17): the defaults, not tuned yet. GazeForwardModel's default
# observation is its image, which an MlpPolicy cannot take: its entries observe the features
# (the target's pixel position and visibility, the head angles). HandEyeReach observes
# features by default.
SMC/GazeForwardModel-v0:
  <<: *ppo-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: features}

SMC/HandEyeReach-v0:
  <<: *ppo-default
  n_timesteps: !!float 5e4

SMC/GazeForwardModelBandit-v0:
  <<: *ppo-bandit
  n_timesteps: !!float 5e3
  env_kwargs: {obs_mode: features}

SMC/HandEyeReachBandit-v0:
  <<: *ppo-bandit

# Throw (added 2026-12-17): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, ball, the target bin).
SMC/Throw-v0:
  <<: *ppo-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

# The 100x budget of DPPT's 180 trials (issue 13's comparison), the state observation and the terminal
# reward (minus the landing distance): both tell it more than DPPT's image and qualitative category.
# Tuned by `smc-zoo tune --algo ppo --env SMC/ThrowBandit-v0 --n-trials 16 -n 6000 --eval-freq 1200
# --eval-episodes 20 --seed 500` on 2026-12-22: best of 16 trials (trial 8, learning-curve score -0.84,
# 6000 steps per trial, final return -0.30; the ArmDynamicsBandit settings it had before score -1.26,
# final -0.87, on the same protocol); the keys it changed come last. Seed 500 (evaluation seeds
# 10500-) is not one the comparison uses.
SMC/ThrowBandit-v0:
  <<: *ppo-bandit
  n_timesteps: !!float 1.8e4
  env_kwargs: {obs_mode: state}
  clip_range: 0.2
  ent_coef: 4.8801360362647806e-05
  gamma: 0.98
  learning_rate: lin_0.00253
  n_epochs: 5
  policy_kwargs: {activation_fn: nn.Tanh, log_std_init: -1.5189676171050264, net_arch: {pi: [64, 64], vf: [64, 64]}, ortho_init: false}

# Screw (added 2026-12-18): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, the cap's top, the grip point, the turns).
SMC/Screw-v0:
  <<: *ppo-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/ScrewBandit-v0:
  <<: *ppo-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}

# Pour (added 2026-12-18): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, bottle, mug, particle fractions).
SMC/Pour-v0:
  <<: *ppo-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/PourBandit-v0:
  <<: *ppo-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}
