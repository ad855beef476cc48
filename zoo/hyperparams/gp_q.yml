# GP-Q (smc_agents.gp_q.GPQ) hyperparameters, keyed by env id; `default` for any other env.
# Besides the zoo's n_timesteps, every key is a GPQ constructor argument (see docs/agents/gp_q.md).
# GP-Q trains on one plain env: n_envs must be 1 and normalize is not supported.

default:
  n_timesteps: 2000

# One-step-backup acting over 25 fixed actions and the goal offsets, as for BallBalance below.
# benchmarks/gp_q_learning.py measures it at 0% success after 5-20 episodes on 3 seeds (GP-MPC:
# 90-100% after 20). Tried on 2026-12-17 (training seed 10, evaluation seeds 2000-2004, 15
# episodes), none above 0%: the one-step backup over 50 actions with gamma 0.95; equation 3.6
# as written (no look) with omega 0, and with omega 1, gamma 0.95 and 4 imagined rollouts; looks
# of 3 and 8 steps holding each action; a 3-step look switching after 1 step. The one-step and
# no-look variants end 0.1-0.4 rad from the target (success needs 0.05 rad, at rest): the
# Q-function does not learn to brake. Looks holding an action pick the zero action: a full
# action held 8 steps moves a joint about 2.6 rad (the model agrees), past every target.
SMC/ArmDynamics-v0:
  n_timesteps: 2000
  lookahead_actions: 25
  goal_offsets: true
  omega: 0.0

# The forward model settings of gp_mpc.yml's BallBalance entry (gentle babbling for at least
# 200 steps), with a smaller model cap: GP-Q queries the model for every imagined transition.
# Acting on a 10-step look through the model (every pair of 7 actions: the first held 2 steps,
# then a ramp to the second; then the Q-function's value) and the ball's offset from the
# set-point as the Q input: mu_q alone hardly ranks actions here (its action lengthscale is ~20
# times the action range), and the one-step backup kept the ball within 5 cm 4% of the time
# after 3,000 steps (cooperative human, seed 0). max_action_change 0.38: every chosen action stays
# within the plank's acceleration limit of the one before (0.4 = 1 m/s^2 * 0.1 s / 0.25 m/s, less
# a margin), so the rate limiter never steps in on a chosen action (seed 0: all 31 training
# interventions came while babbling; 11 actions and no limit: 438). Since 2026-12-17 the babbling
# is held to the same rate: benchmarks/gp_q_learning.py measures 6 interventions on average over
# seeds 0-2 with the cooperative human (43 before), 3 of them angle/height limit hits, and the
# ball held 89% of the time (77% before; numbers of the 2026-12-22 rerun). state_limits
# [[2, -0.15, 0.15]] (since 2026-12-22): the looks keep the model's predicted plank angle within
# 0.15 rad (the layer's limit is 0.2 rad, and braking from full speed needs about 0.07 rad of
# room). Tried with the cooperative human on seeds 0 and 1 (evaluation seeds 500-502), then adopted
# on benchmarks/gp_q_learning.py's results (3 humans x seeds 0-2, evaluation seeds 800-802): over
# the 9 runs 5 interventions and 4 limit hits (all in one early episode of passive seed 1; none in
# the other 8 runs), against 87 and 52 without it, held 86/89/77% (cooperative/passive/noisy)
# against 89/89/74%. Before the fix of the Q-function's rebuild on grown model inputs (it now keeps
# its learned targets), the passive seed-1 run with it lost the ball. benchmarks/gp_q_compare.py
# (seeds 300-304) is its held-out test. A trace of the passive seed-1 run (2026-12-22) puts its 4
# hits where the forward model knew none of the looks' first actions for several steps: the
# fallback then takes the option nearest the model's data, and the plank kept turning into the
# layer's limit. Tried there and not kept: the smallest reachable command instead when the model
# knows no option (a stop at the rate max_action_change allows): no hit, but the run lost the ball
# in every evaluation episode; it rests wherever the model knows nothing, and so learns little.
# omega 0: any uncertainty penalty lost the ball more often in short seeded runs. Chosen by hand
# on development seed 0 with evaluation seeds 500-502 and 600-602; benchmarks/gp_q_learning.py
# measures the rest on other seeds.
SMC/BallBalance-v0:
  n_timesteps: 3000
  max_points: 600
  exploration_scale: 0.3
  exploration_steps: 200
  lookahead_actions: 7
  lookahead_steps: 10
  lookahead_switch: 2
  max_action_change: 0.38
  goal_offsets: true
  omega: 0.0
  state_limits: [[2, -0.15, 0.15]]
