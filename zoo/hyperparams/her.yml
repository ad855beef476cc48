# SAC + HER (stable_baselines3.SAC with replay_buffer_class: HerReplayBuffer), keyed by env id;
# `default` is used for any other env. HER needs a goal-conditioned env: a Dict observation
# (observation, achieved_goal, desired_goal) and a vectorised compute_reward, which the SMC
# goal-reaching tasks give with `obs_mode: goal`.
# Starting point: rl-baselines3-zoo's SAC + HER settings for FetchReach (HerReplayBuffer with
# goal_selection_strategy future and n_sampled_goal 4, MultiInputPolicy) on top of this zoo's SAC
# values; not tuned (smc-zoo tune has no search space for her). learning_starts must exceed one
# episode: HER samples goals from finished episodes only.

default: &her-default
  n_timesteps: !!float 5e4
  policy: MultiInputPolicy
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.95
  tau: 0.02
  train_freq: 8
  gradient_steps: 8
  policy_kwargs: {net_arch: [256, 256]}

# 3-joint arm, 100-step episodes: the goal observation mode, with the learning rate, update
# ratio and warm-up of sac.yml's tuned SMC/ArmDynamics-v0 entry (learning_starts: two episodes).
SMC/ArmDynamics-v0:
  <<: *her-default
  env_kwargs: {obs_mode: goal}
  gamma: 0.98
  learning_rate: 0.0022726571960272383
  learning_starts: 200
  train_freq: 4
  gradient_steps: 4

# HandEyeReach (added 2026-12-17): the marker's pixel is the achieved goal, the target's the
# desired one; 50-step episodes, so learning_starts is two of them. Defaults, not tuned.
SMC/HandEyeReach-v0:
  <<: *her-default
  env_kwargs: {obs_mode: goal}
  learning_starts: 100
