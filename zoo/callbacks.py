"""SB3 callbacks: evaluation at fixed environment-step checkpoints, a recorder of training episodes, and a step progress bar.

Both work for SB3 algorithms and for this project's agents, which call SB3 callbacks once
per environment step and keep `num_timesteps` (the ARS pattern).
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecNormalize, sync_envs_normalization

from zoo import EVAL_OFF


def checkpoint_grid(n_timesteps: int, eval_freq: int) -> list[int]:
    """0, eval_freq, 2 eval_freq, ... and n_timesteps itself: the same for every algorithm ([] for eval_freq -1: no evaluation)."""
    if eval_freq == EVAL_OFF:
        return []
    grid = list(range(0, n_timesteps, eval_freq))
    return grid + [n_timesteps]


def evaluate_episodes(model: Any, eval_env: Any, n_episodes: int, seed: int, deterministic: bool = True) -> dict[str, np.ndarray]:
    """Returns, lengths, success flags and final task errors of `n_episodes` seeded episodes.

    The eval env is reseeded every call, so every checkpoint (and every algorithm with the
    same seed) is evaluated on the same episodes.
    """
    successes: list[float] = []
    errors: list[float] = []

    def on_step(local: dict[str, Any], _globals: dict[str, Any]) -> None:
        if local["done"] and "episode" in local["info"]:
            info = local["info"]
            successes.append(float(info.get("is_success", np.nan)))
            errors.append(float(info.get("task_error", np.nan)))

    eval_env.seed(seed)
    returns, lengths = evaluate_policy(model, eval_env, n_eval_episodes=n_episodes, deterministic=deterministic,
                                       callback=on_step, return_episode_rewards=True, warn=False)
    return {
        "returns": np.asarray(returns, dtype=np.float64),
        "lengths": np.asarray(lengths, dtype=np.int64),
        "successes": np.asarray(successes, dtype=np.float64),
        "task_errors": np.asarray(errors, dtype=np.float64),
    }


class CheckpointEvalCallback(BaseCallback):
    """Evaluate at the checkpoints of `checkpoint_grid`, write `evaluations.npz`, keep `best_model`.

    Stops training once `n_timesteps` environment steps are done (so every algorithm gets
    the same budget, whatever its rollout length). `evaluations.npz` holds SB3's keys
    (`timesteps`, `results`, `ep_lengths`, `successes`, each (checkpoints, episodes)) plus
    `checkpoints` (the nominal grid), `episodes` (training episodes finished),
    `task_errors`, `wall_time` (s since training start) and `eval_time` (s spent evaluating).

    `on_evaluation(timesteps, mean_return)`, if given, is called after every evaluation;
    returning False stops training there (`stopped_early`; used by `smc-zoo tune` to prune).
    With `stop_at_success`, training also stops at the first checkpoint whose success rate is
    at least that (`stopped_early` and `reached_success`): steps-to-threshold comparisons need
    nothing after it, and an expensive agent's later evaluations are saved.
    With `eval_freq` -1 it never evaluates (`eval_env` may be None) and writes nothing, but
    still stops at the budget and counts episodes. `progress`, a StepProgressBar, is told
    when an evaluation starts and ends, so that it shows evaluation as its own phase.
    """

    def __init__(
        self,
        eval_env: Any,
        n_timesteps: int,
        eval_freq: int,
        n_eval_episodes: int,
        eval_seed: int,
        counters: list[Any],
        log_path: str | None = None,
        save_best: Any = None,
        deterministic: bool = True,
        verbose: int = 0,
        on_evaluation: Callable[[int, float], bool] | None = None,
        progress: StepProgressBar | None = None,
        stop_at_success: float | None = None,
    ) -> None:
        super().__init__(verbose)
        self.stop_at_success = stop_at_success
        self.reached_success = False
        self.progress = progress
        self.eval_env = eval_env
        self.n_timesteps = n_timesteps
        self.grid = checkpoint_grid(n_timesteps, eval_freq)
        self.n_eval_episodes = n_eval_episodes
        self.eval_seed = eval_seed
        self.counters = counters
        self.log_path = log_path
        self.save_best = save_best
        self.deterministic = deterministic
        self.on_evaluation = on_evaluation
        self.stopped_early = False
        self.records: dict[str, list[Any]] = {k: [] for k in ("checkpoints", "timesteps", "episodes", "results", "ep_lengths",
                                                              "successes", "task_errors", "wall_time", "eval_time")}
        self.best_mean = -np.inf
        self._next = 0
        self._start = 0.0
        self._eval_seconds = 0.0

    @property
    def episodes(self) -> int:
        return int(sum(counter.episode_count for counter in self.counters))

    @property
    def eval_seconds(self) -> float:
        """Seconds spent evaluating so far."""
        return self._eval_seconds

    def _evaluate(self, checkpoint: int) -> None:
        start = time.perf_counter()
        if self.progress is not None:
            self.progress.start_evaluation(self.num_timesteps)
        if isinstance(self.eval_env, VecNormalize) and self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.model.get_env(), self.eval_env)
        result = evaluate_episodes(self.model, self.eval_env, self.n_eval_episodes, self.eval_seed, self.deterministic)
        self._eval_seconds += time.perf_counter() - start
        if self.progress is not None:
            self.progress.end_evaluation(time.perf_counter() - start)
        for key, value in (("checkpoints", checkpoint), ("timesteps", self.num_timesteps), ("episodes", self.episodes),
                           ("results", result["returns"]), ("ep_lengths", result["lengths"]), ("successes", result["successes"]),
                           ("task_errors", result["task_errors"]), ("wall_time", time.perf_counter() - self._start),
                           ("eval_time", self._eval_seconds)):
            self.records[key].append(value)
        mean = float(result["returns"].mean())
        if self.verbose:
            print(f"eval at {self.num_timesteps} steps ({self.episodes} episodes): return {mean:.2f}, "
                  f"success {np.nanmean(result['successes']):.2f}")
        self.logger.record("eval/mean_reward", mean)
        self.logger.record("eval/success_rate", float(np.nanmean(result["successes"])) if len(result["successes"]) else np.nan)
        if self.log_path is not None:
            self.save()
        if mean > self.best_mean:
            self.best_mean = mean
            if self.save_best is not None:
                self.save_best(self.model)
        if self.on_evaluation is not None and not self.on_evaluation(int(self.num_timesteps), mean):
            self.stopped_early = True
        success = result["successes"]
        if self.stop_at_success is not None and np.isfinite(success).any() and np.nanmean(success) >= self.stop_at_success:
            self.reached_success = self.stopped_early = True

    def save(self) -> None:
        """Write evaluations.npz (atomically)."""
        arrays = {key: np.asarray(values) for key, values in self.records.items()}
        tmp = self.log_path + ".tmp.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, self.log_path)

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        self._catch_up()

    def _catch_up(self) -> None:
        self.num_timesteps = self.model.num_timesteps
        while not self.stopped_early and self._next < len(self.grid) and self.grid[self._next] <= self.num_timesteps:
            checkpoint = self.grid[self._next]
            self._next += 1
            # several checkpoints passed at once (n_envs > eval_freq): evaluate the last one only
            if self._next < len(self.grid) and self.grid[self._next] <= self.num_timesteps:
                continue
            self._evaluate(checkpoint)

    def _on_step(self) -> bool:
        self._catch_up()
        return not self.stopped_early and self.num_timesteps < self.n_timesteps

    def _on_training_end(self) -> None:
        self._catch_up()  # also refreshes num_timesteps
        done = self.records["timesteps"]
        if self.grid and not self.stopped_early and (not done or done[-1] < self.num_timesteps):  # stopped before the last checkpoint
            self._evaluate(self.num_timesteps)


class EpisodeRecorder(BaseCallback):
    """Record every finished training episode and stop training after `max_episodes` of them.

    Each row comes from the Monitor's info at the episode's end: `episode` (1-based, in the
    order they finish), `timesteps` (environment steps done then), `return`, `length`, and the
    info keys of `info_keys` (None where missing). For agents that count their data rules
    (GP-MPC's `total_rules`), `rule_<name>` holds that rule's firings during the episode.
    `on_episodes(n)` is called after each env step at which episodes finished, with the count.
    With several training envs, episodes that finish at the same step are all recorded, so the
    count may pass `max_episodes`.
    """

    def __init__(self, max_episodes: int, info_keys: tuple[str, ...], on_episodes: Callable[[int], None] | None = None,
                 progress: bool = False, desc: str = "") -> None:
        super().__init__()
        self.max_episodes, self.info_keys, self.on_episodes = max_episodes, info_keys, on_episodes
        self.progress, self.desc = progress, desc
        self.rows: list[dict[str, Any]] = []
        self.bar = None
        self._rules: dict[str, int] | None = None

    def agent_rules(self) -> dict[str, int] | None:
        """The agent's cumulative data-rule counts (GP-MPC's `total_rules`), or None if it keeps none."""
        rules = getattr(self.model, "total_rules", None)
        return dict(rules) if isinstance(rules, dict) else None

    def _on_training_start(self) -> None:
        self._rules = self.agent_rules()
        if self.progress:
            from tqdm import tqdm

            self.bar = tqdm(total=self.max_episodes, desc=self.desc, unit="episode", dynamic_ncols=True)

    def _on_step(self) -> bool:
        finished = [i for i, done in enumerate(self.locals["dones"]) if done]
        for index in finished:
            info = self.locals["infos"][index]
            episode = info.get("episode", {})
            row = {"episode": len(self.rows) + 1, "timesteps": int(self.num_timesteps), "return": float(episode.get("r", np.nan)),
                   "length": int(episode.get("l", 0))}
            row.update({key: info.get(key) for key in self.info_keys})
            rules = self.agent_rules()
            if rules is not None and self._rules is not None:
                row.update({f"rule_{name}": count - self._rules.get(name, 0) for name, count in rules.items()})
                self._rules = rules
            self.rows.append(row)
        if finished:
            if self.bar is not None:
                self.bar.update(len(finished))
            if self.on_episodes is not None:
                self.on_episodes(len(self.rows))
        return len(self.rows) < self.max_episodes

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class StepProgressBar(BaseCallback):
    """A tqdm bar over environment steps (works with any algorithm that calls on_step).

    Evaluations show as their own phase ("evaluating at N steps" while they run), and the rate
    is training steps per second of training time, evaluation time excluded."""

    BAR_FORMAT = "{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"

    def __init__(self, total: int, desc: str = "", position: int = 0, leave: bool = True) -> None:
        super().__init__()
        self.total, self.desc, self.position, self.leave = total, desc, position, leave
        self.bar = None
        self._last = 0
        self._start = 0.0
        self._eval_seconds = 0.0

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, desc=self.desc, position=self.position, leave=self.leave,
                        unit="step", dynamic_ncols=True, mininterval=0.5, bar_format=self.BAR_FORMAT)
        self._last = self.num_timesteps
        self._start = time.perf_counter()

    def training_rate(self) -> float:
        """Environment steps per second of training (evaluation time excluded)."""
        seconds = time.perf_counter() - self._start - self._eval_seconds
        return self._last / seconds if seconds > 0 else 0.0

    def start_evaluation(self, timesteps: int) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(f"evaluating at {timesteps} steps", refresh=True)

    def end_evaluation(self, seconds: float) -> None:
        self._eval_seconds += seconds
        if self.bar is not None:
            self.bar.set_postfix_str(self._training_text(), refresh=True)

    def _training_text(self) -> str:
        return f"training {self.training_rate():.0f} steps/s, evaluation {self._eval_seconds:.0f} s"

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(min(self.num_timesteps, self.total) - self._last)
            self._last = min(self.num_timesteps, self.total)
            self.bar.set_postfix_str(self._training_text(), refresh=False)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(self._training_text(), refresh=True)
            self.bar.close()
