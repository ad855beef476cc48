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

SMC/ArmDynamics-v0:
  <<: *a2c-default

SMC/BallBalance-v0:
  <<: *a2c-default
  n_timesteps: !!float 3e5
  gamma: 0.99

SMC/ArmDynamicsBandit-v0: &a2c-bandit
  <<: *a2c-default
  n_timesteps: !!float 2e4
  n_steps: 16
  gamma: 0.0
  gae_lambda: 1.0
  normalize: {norm_obs: true, norm_reward: false}

SMC/BallBalanceBandit-v0:
  <<: *a2c-bandit
