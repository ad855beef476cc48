"""A whole planning horizon through a GP forward model in one compiled call (numba).

A planner evaluates the same short rollout (8 steps, a batch of one or two sequences) ten
times a decision; in numpy each step is some thirty array operations on arrays of a few
hundred numbers, and their call overhead, not the arithmetic, set the decision time. This
kernel does the same arithmetic as `ExactGP.predict_with_grad` (SE-ARD kernel, mean, latent
variance and their input gradients) and `GPForwardModel`'s state-delta step, for every step
of the horizon, in loops that numba compiles once (cached on disk after the first run).
Without fastmath, so the result is the same on every run.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def mean_rollout(state, actions, state_inputs, action_inputs, outputs, center, inv_ls, log_signal_var, signal_vars, scaled_inputs,
                 scaled_inputs_t, half_sq_norms, alpha, y_mean, kinv, weights, bias, checked, disturbance):  # pragma: no cover - compiled
    """Follow the predictive mean from `state` (S,) under `actions` (B, H, A).

    The GP's arrays are `ExactGP.prediction_arrays()`; `weights` (X, O) and `bias` (O,) the linear mean.
    The first `checked` steps also get the normalised latent variance (`ratio`, the trust
    region's measure) and its gradient; later ones report nan. `disturbance` (S,) is added to
    every next state. Returns states (H+1, B, S), ratios (B, H), d_next_d_state (H, B, S, S),
    d_next_d_action (H, B, S, A), d_ratio_d_state (H, B, S), d_ratio_d_action (H, B, A).
    """
    batch, horizon, action_dim = actions.shape
    state_dim, n_outputs, n_points = state.shape[0], outputs.shape[0], scaled_inputs.shape[1]
    n_state_inputs, n_action_inputs = state_inputs.shape[0], action_inputs.shape[0]
    n_inputs = n_state_inputs + n_action_inputs
    states = np.empty((horizon + 1, batch, state_dim))
    ratios = np.full((batch, horizon), np.nan)
    d_state = np.zeros((horizon, batch, state_dim, state_dim))
    d_action = np.zeros((horizon, batch, state_dim, action_dim))
    d_ratio_state = np.zeros((horizon, batch, state_dim))
    d_ratio_action = np.zeros((horizon, batch, action_dim))
    x, z = np.empty(n_inputs), np.empty(n_inputs)
    k, solved = np.empty(n_points), np.empty(n_points)
    d_delta, d_ratio, pulled = np.empty(n_inputs), np.empty(n_inputs), np.empty(n_inputs)
    for b in range(batch):
        states[0, b] = state
    for h in range(horizon):
        with_variance = h < checked
        for b in range(batch):
            current = states[h, b]
            for j in range(n_state_inputs):
                x[j] = current[state_inputs[j]]
            for j in range(n_action_inputs):
                x[n_state_inputs + j] = actions[b, h, action_inputs[j]]
            following = states[h + 1, b]
            following[:] = current
            ratio = 0.0
            d_ratio[:] = 0.0
            for i in range(state_dim):
                d_state[h, b, i, i] = 1.0
            for o in range(n_outputs):
                half_sq = 0.0
                for j in range(n_inputs):
                    z[j] = (x[j] - center[j]) * inv_ls[o, j]
                    half_sq += 0.5 * z[j] * z[j]
                # one pass over the points: k_i, the mean, and sum_i k_i alpha_i Z_ij (accumulated along j)
                mean = 0.0
                pulled[:] = 0.0
                for i in range(n_points):
                    k[i] = log_signal_var[o] - half_sq - half_sq_norms[o, i]
                for j in range(n_inputs):  # the exponents z.Z_i, along the points (a loop the compiler vectorises)
                    for i in range(n_points):
                        k[i] += z[j] * scaled_inputs_t[o, j, i]
                for i in range(n_points):
                    k[i] = np.exp(min(k[i], log_signal_var[o]))
                    weighted = k[i] * alpha[o, i]
                    mean += weighted
                    for j in range(n_inputs):
                        pulled[j] += weighted * scaled_inputs[o, i, j]
                # d mean / d x_j = -(z_j mean - sum_i k_i alpha_i Z_ij) / l_j, plus the linear mean's weight
                delta = mean + y_mean[o] + bias[o]
                for j in range(n_inputs):
                    d_delta[j] = -(z[j] * mean - pulled[j]) * inv_ls[o, j] + weights[j, o]
                    delta += x[j] * weights[j, o]
                row = outputs[o]
                following[row] += delta
                for j in range(n_state_inputs):
                    d_state[h, b, row, state_inputs[j]] += d_delta[j]
                for j in range(n_action_inputs):
                    d_action[h, b, row, action_inputs[j]] += d_delta[n_state_inputs + j]
                if with_variance:
                    # latent variance sf^2 - k K^-1 k, normalised by sf^2 and averaged over the outputs
                    solved[:] = 0.0
                    for m in range(n_points):  # K^-1 k, row by row of the symmetric K^-1 (vectorised, no BLAS threads)
                        for i in range(n_points):
                            solved[i] += kinv[o, m, i] * k[m]
                    explained = 0.0
                    pulled[:] = 0.0
                    for i in range(n_points):
                        product = k[i] * solved[i]
                        explained += product
                        for j in range(n_inputs):
                            pulled[j] += product * scaled_inputs[o, i, j]
                    scale = 1.0 / (signal_vars[o] * n_outputs)
                    ratio += max(signal_vars[o] - explained, 0.0) * scale
                    for j in range(n_inputs):
                        d_ratio[j] += 2.0 * (z[j] * explained - pulled[j]) * inv_ls[o, j] * scale
            for i in range(state_dim):
                following[i] += disturbance[i]
            if with_variance:
                ratios[b, h] = ratio
                for j in range(n_state_inputs):
                    d_ratio_state[h, b, state_inputs[j]] = d_ratio[j]
                for j in range(n_action_inputs):
                    d_ratio_action[h, b, action_inputs[j]] = d_ratio[n_state_inputs + j]
    return states, ratios, d_state, d_action, d_ratio_state, d_ratio_action
