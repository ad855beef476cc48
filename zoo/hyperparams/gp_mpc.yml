# GP-MPC (smc_agents.gp_mpc.GPMPC) hyperparameters, keyed by env id; `default` for any other env.
# Zoo keys only so far (n_timesteps); add GPMPC constructor arguments beside them.
# GP-MPC trains on one plain env: n_envs must be 1 and normalize is not supported.

default:
  n_timesteps: 2000

SMC/ArmDynamics-v0:
  n_timesteps: 2000

SMC/BallBalance-v0:
  n_timesteps: 3000
