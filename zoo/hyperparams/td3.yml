# TD3 hyperparameters, keyed by env id; `default` is used for any other env.
# Starting point: rl-baselines3-zoo's TD3 MuJoCo settings (Gaussian action noise 0.1),
# with a smaller warm-up and network for these small tasks (see docs/zoo.md).

default: &td3-default
  n_timesteps: !!float 5e4
  policy: MlpPolicy
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 200
  batch_size: 256
  gamma: 0.98
  train_freq: 8
  gradient_steps: 8
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: {net_arch: [256, 256]}

# Tuned by `smc-zoo tune --algo td3 --env SMC/ArmDynamics-v0` on 2026-12-14: best of 8 trials (trial 4, learning-curve score -35.72, 5000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/ArmDynamics-v0:
  <<: *td3-default
  batch_size: 64
  gamma: 0.95
  learning_rate: 0.002475336379113737
  learning_starts: 500
  noise_std: 0.21717098700141932
  tau: 0.05

# Tuned by `smc-zoo tune --algo td3 --env SMC/BallBalance-v0` on 2026-12-15: best of 9 trials (trial 2, learning-curve score 93.49, 5000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
# Checked on 2026-12-17 by benchmarks/fair_headline.py (seeds 0-2, 15,000 steps): the `default` entry did better
# (success-curve area 0.44 against this entry's 0.19), so the headline runs TD3 with the default; a longer,
# multi-seed search would be needed before this entry is trusted.
SMC/BallBalance-v0:
  <<: *td3-default
  n_timesteps: !!float 1e5
  batch_size: 64
  gradient_steps: 4
  learning_rate: 0.0002923653641656045
  learning_starts: 1000
  noise_std: 0.17905380973133744
  tau: 0.01
  train_freq: 4

# Tuned by `smc-zoo tune --algo td3 --env SMC/ArmDynamicsBandit-v0` on 2026-12-14: best of 6 trials (trial 1, learning-curve score -0.58, 2000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/ArmDynamicsBandit-v0: &td3-bandit
  <<: *td3-default
  n_timesteps: !!float 2e4
  batch_size: 128
  gamma: 0.95
  gradient_steps: 4
  learning_rate: 0.00016283591083632567
  learning_starts: 200
  noise_std: 0.07107891507024444
  tau: 0.02
  train_freq: 4

# Tuned by `smc-zoo tune --algo td3 --env SMC/BallBalanceBandit-v0` on 2026-12-15: best of 6 trials (trial 1, learning-curve score -0.51, 2000 steps per trial);
# the best trial's settings are those of the ArmDynamicsBandit entry (scripts/tune_baselines.sh reproduces the search).
SMC/BallBalanceBandit-v0:
  <<: *td3-bandit

# The camera tasks (added 2026-12-17): the defaults, not tuned yet. GazeForwardModel's default
# observation is its image, which an MlpPolicy cannot take: its entries observe the features
# (the target's pixel position and visibility, the head angles). HandEyeReach observes
# features by default.
SMC/GazeForwardModel-v0:
  <<: *td3-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: features}

SMC/HandEyeReach-v0:
  <<: *td3-default
  n_timesteps: !!float 5e4

SMC/GazeForwardModelBandit-v0:
  <<: *td3-bandit
  n_timesteps: !!float 5e3
  env_kwargs: {obs_mode: features}

SMC/HandEyeReachBandit-v0:
  <<: *td3-bandit

# Throw (added 2026-12-17): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, ball, the target bin).
SMC/Throw-v0:
  <<: *td3-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/ThrowBandit-v0:
  <<: *td3-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}

# Screw (added 2026-12-18): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, the cap's top, the grip point, the turns).
SMC/Screw-v0:
  <<: *td3-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/ScrewBandit-v0:
  <<: *td3-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}

# Pour (added 2026-12-18): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, bottle, mug, particle fractions).
SMC/Pour-v0:
  <<: *td3-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/PourBandit-v0:
  <<: *td3-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}
