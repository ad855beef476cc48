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

SMC/ArmDynamics-v0:
  <<: *td3-default

SMC/BallBalance-v0:
  <<: *td3-default
  n_timesteps: !!float 1e5
  gamma: 0.99
  learning_starts: 600

SMC/ArmDynamicsBandit-v0: &td3-bandit
  <<: *td3-default
  n_timesteps: !!float 2e4
  learning_starts: 100
  train_freq: 1
  gradient_steps: 1
  gamma: 0.0
  noise_std: 0.2

SMC/BallBalanceBandit-v0:
  <<: *td3-bandit
