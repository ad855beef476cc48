# GP-Q (smc_agents.gp_q.GPQ) hyperparameters, keyed by env id; `default` for any other env.
# Besides the zoo's n_timesteps, every key is a GPQ constructor argument (see docs/agents/gp_q.md).
# GP-Q trains on one plain env: n_envs must be 1 and normalize is not supported.

default:
  n_timesteps: 2000

# One-step-backup acting over 25 fixed actions and the goal offsets, as for BallBalance below
# (chosen by hand in short seeded runs; no committed script measures ArmDynamics yet).
SMC/ArmDynamics-v0:
  n_timesteps: 2000
  lookahead_actions: 25
  goal_offsets: true
  omega: 0.0

# The forward model settings of gp_mpc.yml's BallBalance entry (gentle babbling for at least
# 200 steps), with a smaller model cap: GP-Q queries the model for every imagined transition.
# Acting on the one-step backup over 21 actions (mu_q alone hardly ranks actions here: its action
# lengthscale is ~20 times the action range) and the ball's offset from the set-point as the Q input.
# omega 0: chosen by hand in short seeded runs, where any uncertainty penalty lost the ball more often;
# tests/test_gp_q.py checks these settings beat holding still (benchmarks/gp_q_learning.py measures the rest).
SMC/BallBalance-v0:
  n_timesteps: 3000
  max_points: 600
  exploration_scale: 0.3
  exploration_steps: 200
  lookahead_actions: 21
  goal_offsets: true
  omega: 0.0
