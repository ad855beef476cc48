# GP-MPC (smc_agents.gp_mpc.GPMPC) hyperparameters, keyed by env id; `default` for any other env.
# Besides the zoo's n_timesteps, every key is a GPMPC constructor argument (see docs/agents/gp_mpc.md).
# GP-MPC trains on one plain env: n_envs must be 1 and normalize is not supported.

default:
  n_timesteps: 2000

SMC/ArmDynamics-v0:
  n_timesteps: 2000

# The ball is a triple integrator of the robot's velocity command: plan 1.5 s ahead, keep
# the first 2 planned steps in the trust region, and babble gently (the ball stays on the
# plank longer) for at least 200 steps. The data about recovering from large deviations is
# the oldest, so the dataset cap is raised from the default 500 to 1,500, to keep it longer
# (a choice made by hand: no committed script compares caps). smoothness stays at 1.0, the
# value benchmarks/gp_mpc_learning.py measures these settings with (the default became 3.0,
# then 6.0, for ArmDynamics, where it stops the arm chattering under a payload). disturbance_rate stays at
# 0 (the estimate off), the value those results were measured with; on ArmDynamics the default
# 0.3 is measured by benchmarks/gp_mpc_pace.py, and on BallBalance it is not measured yet.
SMC/BallBalance-v0:
  n_timesteps: 3000
  horizon: 15
  variance_steps: 2
  max_points: 1500
  exploration_scale: 0.3
  exploration_steps: 200
  smoothness: 1.0
  disturbance_rate: 0.0

# The camera tasks (added 2026-12-17), default GPMPC settings (HandEyeReach keeps the smoothness it was measured with). GazeForwardModel plans on its
# state (head angles, the target in the eye's frame): its features carry no cost. HandEyeReach
# plans on its features (task_cost takes them): how the hand moves in the image.
SMC/GazeForwardModel-v0:
  n_timesteps: 500
  env_kwargs: {obs_mode: state}

SMC/HandEyeReach-v0:
  n_timesteps: 1000
  smoothness: 3.0  # the value benchmarks/gp_mpc_hand_eye.py measured (the default became 6.0 on 2026-12-20)

# Throw (added 2026-12-17): the default settings on the state observation (the image has no
# task_cost); the landing distance is a terminal cost, which GP-MPC's short horizon hardly sees.
SMC/Throw-v0:
  n_timesteps: 1000
  env_kwargs: {obs_mode: state}

# Screw (added 2026-12-18): the default settings on the state observation (the image has no
# task_cost); its dense cost leads the grip point to the cap's top.
SMC/Screw-v0:
  n_timesteps: 1000
  env_kwargs: {obs_mode: state}

# Pour (added 2026-12-18): the default settings on the state observation (the image has no
# task_cost); the pour's reward comes as the particles land in the mug, late in the episode.
SMC/Pour-v0:
  n_timesteps: 1000
  env_kwargs: {obs_mode: state}
