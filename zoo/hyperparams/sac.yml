# SAC hyperparameters, keyed by env id; `default` is used for any other env.
# Zoo keys: n_timesteps, n_envs, normalize, env_kwargs, policy, noise_type, noise_std;
# everything else goes to stable_baselines3.SAC. Schedules: lin_<initial value>.
# Starting point: rl-baselines3-zoo's SAC settings for small continuous-control tasks
# (Pendulum / Reacher), scaled to these tasks' episode lengths (see docs/zoo.md).

default: &sac-default
  n_timesteps: !!float 5e4
  policy: MlpPolicy
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 200
  batch_size: 256
  gamma: 0.98
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: {net_arch: [256, 256]}

# 3-joint arm, 100-step episodes, dense reward -||q - q*|| - 0.01 ||dq||^2 - 0.01 ||a||^2.
# Tuned by `smc-zoo tune --algo sac --env SMC/ArmDynamics-v0` on 2026-12-14: best of 8 trials (trial 6, learning-curve score -27.51, 5000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/ArmDynamics-v0:
  <<: *sac-default
  n_timesteps: !!float 5e4
  gradient_steps: 4
  learning_rate: 0.0022726571960272383
  train_freq: 4

# plank + ball, 300-step episodes, 1-D action.
# Tuned by `smc-zoo tune --algo sac --env SMC/BallBalance-v0` on 2026-12-15: best of 8 trials (trial 7, learning-curve score 226.43, 5000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/BallBalance-v0:
  <<: *sac-default
  n_timesteps: !!float 1e5
  gradient_steps: 4
  learning_rate: 0.002716320266195137
  train_freq: 4

# Bandit ids: one decision (a whole open-loop trajectory) per episode, so
# there is nothing to bootstrap: learn from every decision.
# Tuned by `smc-zoo tune --algo sac --env SMC/ArmDynamicsBandit-v0` on 2026-12-14: best of 6 trials (trial 3, learning-curve score -0.68, 2000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/ArmDynamicsBandit-v0: &sac-bandit
  <<: *sac-default
  n_timesteps: !!float 2e4
  batch_size: 128
  gamma: 0.99
  gradient_steps: 16
  learning_rate: 0.0001391330668927705
  learning_starts: 1000
  tau: 0.005
  train_freq: 16

# Tuned by `smc-zoo tune --algo sac --env SMC/BallBalanceBandit-v0` on 2026-12-15: best of 6 trials (trial 2, learning-curve score -0.51, 2000 steps per trial);
# the keys it changed come last (scripts/tune_baselines.sh reproduces the search).
SMC/BallBalanceBandit-v0:
  <<: *sac-bandit
  batch_size: 256
  gradient_steps: 1
  learning_rate: 0.00020453166444527109
  learning_starts: 200
  tau: 0.05
  train_freq: 1

# The camera tasks (added 2026-12-17): the defaults, not tuned yet. GazeForwardModel's default
# observation is its image, which an MlpPolicy cannot take: its entries observe the features
# (the target's pixel position and visibility, the head angles). HandEyeReach observes
# features by default.
SMC/GazeForwardModel-v0:
  <<: *sac-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: features}

SMC/HandEyeReach-v0:
  <<: *sac-default
  n_timesteps: !!float 5e4

SMC/GazeForwardModelBandit-v0:
  <<: *sac-bandit
  n_timesteps: !!float 5e3
  env_kwargs: {obs_mode: features}

SMC/HandEyeReachBandit-v0:
  <<: *sac-bandit

# Throw (added 2026-12-17): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, ball, the target bin).
SMC/Throw-v0:
  <<: *sac-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

# The 100x budget of DPPT's 180 trials (issue 13's comparison): the settings tuned on ArmDynamicsBandit
# (a bandit with a whole trajectory as its action), the state observation and the terminal reward
# (minus the landing distance): both tell it more than DPPT's image and qualitative category.
SMC/ThrowBandit-v0:
  <<: *sac-bandit
  n_timesteps: !!float 1.8e4
  env_kwargs: {obs_mode: state}

# Screw (added 2026-12-18): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, the cap's top, the grip point, the turns).
SMC/Screw-v0:
  <<: *sac-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/ScrewBandit-v0:
  <<: *sac-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}

# Pour (added 2026-12-18): the defaults, not tuned. Its default observation is the image, which
# an MlpPolicy cannot take: these entries observe the state (joints, bottle, mug, particle fractions).
SMC/Pour-v0:
  <<: *sac-default
  n_timesteps: !!float 2e4
  env_kwargs: {obs_mode: state}

SMC/PourBandit-v0:
  <<: *sac-bandit
  n_timesteps: !!float 2e3
  env_kwargs: {obs_mode: state}
