# GP-Q (smc_agents.gp_q.GPQ) hyperparameters, keyed by env id; `default` for any other env.
# Besides the zoo's n_timesteps, every key is a GPQ constructor argument (see docs/agents/gp_q.md).
# GP-Q trains on one plain env: n_envs must be 1 and normalize is not supported.

default:
  n_timesteps: 2000

SMC/ArmDynamics-v0:
  n_timesteps: 2000

# The forward model settings of gp_mpc.yml's BallBalance entry (gentle babbling for at least
# 200 steps), with a smaller model cap: GP-Q queries the model for every imagined transition.
SMC/BallBalance-v0:
  n_timesteps: 3000
  max_points: 600
  exploration_scale: 0.3
  exploration_steps: 200
