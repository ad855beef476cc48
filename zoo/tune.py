"""Hyperparameter search with Optuna: `smc-zoo tune --algo ALGO --env ENV --n-trials N`.

Each trial samples hyperparameters from the algorithm's search space (`SEARCH_SPACES`),
trains one ordinary zoo run with them on top of the env's entry in
`zoo/hyperparams/<algo>.yml`, and scores it by the area under its learning curve: the mean,
over the evaluation checkpoints, of the mean evaluation return. That rewards what the zoo
compares, a good final policy reached with little data, where rl-baselines3-zoo scores the
last evaluation only. A median pruner stops trials whose running score falls below the
median of earlier trials at the same checkpoint.

Everything lives in `LOGDIR/tune/ALGO/ENV/`:

    study.db      the Optuna study (SQLite): rerunning the same command resumes it and
                  runs only the trials still missing
    trial_K/      each trial's run folder (the `smc-zoo train` layout)
    trials.csv    one row per trial: number, state, score, parameters
    best.yml      the best trial's entry, ready to paste into zoo/hyperparams/<algo>.yml
    tune.png      score per trial and the best so far
"""

from __future__ import annotations

import csv
import datetime
import os
from typing import Any, Callable

import numpy as np
import yaml

from zoo import EVAL_OFF
from zoo.envs import check_env_id, env_name
from zoo.hyperparams import get_hyperparams
from zoo.train import RunSpec, resolve, train

OPTUNA_MISSING = ("smc-zoo tune needs Optuna, which is not installed; install the extra with "
                  "`pip install -e \".[tune]\"` (or `pip install optuna`)")
SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "none")


def _off_policy(trial: Any) -> dict[str, Any]:
    """SAC and TD3: learning rate, discount, batch, update ratio, warm-up, network width."""
    train_freq = trial.suggest_categorical("train_freq", [1, 4, 8, 16])
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.95, 0.98, 0.99]),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256]),
        "tau": trial.suggest_categorical("tau", [0.005, 0.01, 0.02, 0.05]),
        "train_freq": train_freq,
        "gradient_steps": train_freq,  # one gradient step per environment step, in bursts
        "learning_starts": trial.suggest_categorical("learning_starts", [100, 200, 500, 1000]),
        "policy_kwargs": {"net_arch": trial.suggest_categorical("net_arch", ["small", "medium"])},
    }


def _td3(trial: Any) -> dict[str, Any]:
    return {**_off_policy(trial), "noise_std": trial.suggest_float("noise_std", 0.05, 0.4)}


def _on_policy(trial: Any) -> dict[str, Any]:
    """PPO and A2C share these: discount, GAE, learning rate, entropy, initial action noise."""
    return {
        "gamma": trial.suggest_categorical("gamma", [0.95, 0.98, 0.99]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.8, 0.9, 0.95, 0.98]),
        "learning_rate": f"lin_{trial.suggest_float('learning_rate', 1e-4, 3e-3, log=True):.3g}",
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True),
        "policy_kwargs": {"log_std_init": trial.suggest_float("log_std_init", -2.0, 0.0),
                          "net_arch": trial.suggest_categorical("net_arch", ["small", "medium"])},
    }


def _ppo(trial: Any) -> dict[str, Any]:
    params = _on_policy(trial)
    params.update(n_steps=trial.suggest_categorical("n_steps", [128, 256, 512, 1024]),
                  batch_size=trial.suggest_categorical("batch_size", [32, 64, 128]),
                  n_epochs=trial.suggest_categorical("n_epochs", [5, 10, 20]),
                  clip_range=trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]))
    return params


def _a2c(trial: Any) -> dict[str, Any]:
    params = _on_policy(trial)
    params.update(n_steps=trial.suggest_categorical("n_steps", [5, 8, 16, 32]),
                  vf_coef=trial.suggest_float("vf_coef", 0.2, 1.0))
    return params


def _gp_mpc(trial: Any) -> dict[str, Any]:
    """GP-MPC: how far it plans, how far it trusts its model, how it babbles."""
    return {
        "horizon": trial.suggest_int("horizon", 4, 20),
        "variance_bound": trial.suggest_float("variance_bound", 0.05, 0.5, log=True),
        "exploration_scale": trial.suggest_float("exploration_scale", 0.2, 1.0),
        "smoothness": trial.suggest_float("smoothness", 0.0, 3.0),
    }


SEARCH_SPACES: dict[str, Callable[[Any], dict[str, Any]]] = {
    "sac": _off_policy, "td3": _td3, "ppo": _ppo, "a2c": _a2c, "gp_mpc": _gp_mpc,
}
NET_ARCH = {  # named sizes, so that the sampler sees categories, not lists
    "small": {"sac": [64, 64], "td3": [64, 64], "ppo": {"pi": [64, 64], "vf": [64, 64]}, "a2c": {"pi": [64, 64], "vf": [64, 64]}},
    "medium": {"sac": [256, 256], "td3": [256, 256], "ppo": {"pi": [256, 256], "vf": [256, 256]},
               "a2c": {"pi": [256, 256], "vf": [256, 256]}},
}


def sample_hyperparams(algo: str, trial: Any, base: dict[str, Any]) -> dict[str, Any]:
    """A trial's hyperparameters as overrides of `base` (the env's file entry); policy_kwargs merge."""
    if algo not in SEARCH_SPACES:
        raise ValueError(f"no search space for algo {algo!r}; algorithms with one: {sorted(SEARCH_SPACES)}")
    params = SEARCH_SPACES[algo](trial)
    if "policy_kwargs" in params:
        sampled = dict(params["policy_kwargs"])
        if "net_arch" in sampled:
            sampled["net_arch"] = NET_ARCH[sampled["net_arch"]][algo]
        params["policy_kwargs"] = {**(base.get("policy_kwargs") or {}), **sampled}
    return params


def learning_curve_score(returns: list[float]) -> float:
    """Area under the learning curve: the mean of the mean evaluation returns so far."""
    return float(np.mean(returns))


def study_dir(log_folder: str, algo: str, env_id: str) -> str:
    return os.path.join(log_folder, "tune", algo, env_name(env_id))


def tune(
    algo: str,
    env_id: str,
    n_trials: int,
    log_folder: str = "logs",
    n_timesteps: int | None = None,
    eval_freq: int | None = None,
    eval_episodes: int = 5,
    seed: int = 0,
    sampler: str = "tpe",
    pruner: str = "median",
    n_startup_trials: int = 5,
    env_kwargs: dict[str, Any] | None = None,
    num_threads: int = 1,
    log: Callable[[str], None] = print,
    reset_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a study until it holds `n_trials` finished or pruned trials; returns its summary.

    A trial that crashes is recorded as failed (its run's envs are closed by `train`)."""
    try:
        import optuna
    except ImportError:
        raise ValueError(OPTUNA_MISSING) from None
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler={sampler!r} is not accepted; accepted values: {SAMPLERS}")
    if pruner not in PRUNERS:
        raise ValueError(f"pruner={pruner!r} is not accepted; accepted values: {PRUNERS}")
    if n_trials <= 0:
        raise ValueError(f"--n-trials must be positive, got {n_trials}")
    env_id = check_env_id(env_id)
    if algo not in SEARCH_SPACES:
        raise ValueError(f"no search space for algo {algo!r}; algorithms with one: {sorted(SEARCH_SPACES)}")
    if eval_freq == EVAL_OFF:
        raise ValueError("tune scores trials by their evaluations: --eval-freq -1 (no evaluation) is for train only")
    probe = resolve(RunSpec(algo, env_id, seed, n_timesteps, eval_freq, eval_episodes, {}, dict(env_kwargs or {}),
                            reset_options=dict(reset_options or {})))
    base, entry = get_hyperparams(probe.spec.hyperparams_path(), env_id)
    folder = study_dir(log_folder, algo, env_id)
    os.makedirs(folder, exist_ok=True)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    samplers = {"tpe": lambda: optuna.samplers.TPESampler(n_startup_trials=n_startup_trials, seed=seed),
                "random": lambda: optuna.samplers.RandomSampler(seed=seed)}
    pruners = {"median": lambda: optuna.pruners.MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=1),
               "none": optuna.pruners.NopPruner}
    study = optuna.create_study(study_name=f"{algo}-{env_name(env_id)}", storage=f"sqlite:///{os.path.join(folder, 'study.db')}",
                                direction="maximize", sampler=samplers[sampler](), pruner=pruners[pruner](), load_if_exists=True)
    done_states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    done = sum(t.state in done_states for t in study.trials)
    if done:
        log(f"resuming {folder}: {done} of {n_trials} trials done")

    def objective(trial: Any) -> float:
        params = sample_hyperparams(algo, trial, base)
        run = RunSpec(algo, env_id, seed, n_timesteps, eval_freq, eval_episodes, params, dict(env_kwargs or {}),
                      reset_options=dict(reset_options or {}))
        returns: list[float] = []

        def on_evaluation(timesteps: int, mean_return: float) -> bool:
            returns.append(mean_return)
            trial.report(learning_curve_score(returns), len(returns) - 1)
            return timesteps >= probe.n_timesteps or not trial.should_prune()  # a finished run is never pruned

        record = train(run, log_folder, run_dir=os.path.join(folder, f"trial_{trial.number}"), num_threads=num_threads,
                       on_evaluation=on_evaluation)
        trial.set_user_attr("run_dir", f"trial_{trial.number}")
        trial.set_user_attr("wall_time_s", record["wall_time_s"])
        score = learning_curve_score(returns)
        state = "pruned" if record["stopped_early"] else "finished"
        log(f"trial {trial.number}: {state} after {record['timesteps']} steps ({record['wall_time_s']:.0f} s), "
            f"score {score:.2f} (final return {returns[-1]:.2f}); params {trial.params}")
        if record["stopped_early"]:
            raise optuna.TrialPruned()
        return score

    for _ in range(max(n_trials - done, 0)):
        study.optimize(objective, n_trials=1, catch=(Exception,))
    return write_results(study, folder, algo, env_id, entry, base)


def write_results(study: Any, folder: str, algo: str, env_id: str, entry: str, base: dict[str, Any]) -> dict[str, Any]:
    """trials.csv, best.yml and tune.png from a study."""
    import optuna

    trials = sorted(study.trials, key=lambda t: t.number)
    names = sorted({name for t in trials for name in t.params})
    with open(os.path.join(folder, "trials.csv"), "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["number", "state", "score", "wall_time_s", *names])
        for t in trials:
            writer.writerow([t.number, t.state.name.lower(), "" if t.value is None else f"{t.value:.6g}",
                             f"{t.user_attrs.get('wall_time_s', float('nan')):.1f}", *[t.params.get(n, "") for n in names]])
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    summary: dict[str, Any] = {"folder": folder, "trials": len(trials), "complete": len(complete),
                               "pruned": sum(t.state == optuna.trial.TrialState.PRUNED for t in trials),
                               "failed": sum(t.state == optuna.trial.TrialState.FAIL for t in trials)}
    if complete:
        best = study.best_trial

        params = sample_hyperparams(algo, optuna.trial.FixedTrial(best.params), base)  # replays the best trial
        record_path = os.path.join(folder, best.user_attrs.get("run_dir", ""), env_name(env_id), "args.yml")
        n_timesteps = None
        if os.path.exists(record_path):
            with open(record_path) as handle:
                n_timesteps = (yaml.safe_load(handle) or {}).get("n_timesteps")
        header = (f"# Tuned by `smc-zoo tune --algo {algo} --env {env_id}` on {datetime.date.today().isoformat()}: "
                  f"best of {len(trials)} trials (trial {best.number}, learning-curve score {best.value:.2f}, "
                  f"{n_timesteps} steps per trial), on top of the '{entry}' entry.\n")
        with open(os.path.join(folder, "best.yml"), "w") as handle:
            handle.write(header)
            entry_values = {**base, **params}
            if isinstance(entry_values.get("n_timesteps"), float) and entry_values["n_timesteps"].is_integer():
                entry_values["n_timesteps"] = int(entry_values["n_timesteps"])
            yaml.safe_dump({env_id: entry_values}, handle, sort_keys=True, default_flow_style=None)
        summary.update(best_number=best.number, best_score=float(best.value), best_params=params)
    _plot(trials, os.path.join(folder, "tune.png"), f"{algo} on {env_id}")
    return summary


def _plot(trials: list[Any], path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    scored = [(t.number, t.value) for t in trials if t.value is not None]
    pruned = [(t.number, t.intermediate_values[max(t.intermediate_values)]) for t in trials
              if t.value is None and t.intermediate_values]
    if scored:
        numbers, values = zip(*scored)
        ax.plot(numbers, values, "o", label="finished trial")
        ax.plot(numbers, np.maximum.accumulate(values), "-", label="best so far")
    if pruned:
        numbers, values = zip(*pruned)
        ax.plot(numbers, values, "x", color="grey", label="pruned (score when stopped)")
    ax.set_xlabel("trial")
    ax.set_ylabel("learning-curve score (mean eval return)")
    ax.set_title(title)
    if scored or pruned:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
