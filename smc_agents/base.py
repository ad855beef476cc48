"""What every SMC agent shares of SB3's surface (`BaseAlgorithm`), written once.

GPMPC (and GPQ on it) and DPPT (and EMGuidedRL on it) keep their own `learn`, `predict`,
`save` and `load`: their state is too different (a GP's arrays in an `.npz`, torch modules in a
`.pt`). What they share is here: named hyperparameters, the episode statistics a save keeps and
a load restores, the load-time overrides (`seed=`, `verbose=`), the logger records every SB3
algorithm writes, and no torch save parameters (neither format unpickles code).
"""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm


class SMCAlgorithm(BaseAlgorithm):
    """SB3's `BaseAlgorithm` with what the SMC agents share; a subclass sets `hyperparameter_names`."""

    hyperparameter_names: tuple[str, ...] = ()  # the constructor arguments `save` records and `load` rebuilds from

    @property
    def hyperparameters(self) -> dict[str, Any]:
        """The hyperparameters' current values (attributes may be changed after construction)."""
        return {name: getattr(self, name) for name in self.hyperparameter_names}

    def _statistics(self) -> dict[str, Any]:
        """The counters and episode statistics a save keeps (JSON values)."""
        return {
            "seed": self.seed, "verbose": self.verbose, "num_timesteps": self.num_timesteps, "episodes": self._episode_num,
            "ep_info_buffer": None if self.ep_info_buffer is None else list(self.ep_info_buffer),
            "ep_success_buffer": None if self.ep_success_buffer is None else [bool(x) for x in self.ep_success_buffer],
        }

    def _restore_statistics(self, meta: dict[str, Any]) -> None:
        """Restore what `_statistics` kept."""
        self.num_timesteps, self._episode_num = meta["num_timesteps"], meta["episodes"]
        if meta.get("ep_info_buffer") is not None:
            self.ep_info_buffer = deque(meta["ep_info_buffer"], maxlen=self._stats_window_size)
            self.ep_success_buffer = deque(meta["ep_success_buffer"] or [], maxlen=self._stats_window_size)

    @staticmethod
    def _load_arguments(meta: dict[str, Any], kwargs: dict[str, Any]) -> tuple[Any, int, dict[str, Any]]:
        """(seed, verbose, hyperparameter overrides) for `load`: `seed=` and `verbose=` in `kwargs` win over the saved ones."""
        overrides = dict(kwargs)
        seed = overrides.pop("seed", meta["seed"])
        verbose = overrides.pop("verbose", meta.get("verbose", 0))
        return seed, verbose, overrides

    def _record_rollout_and_time(self) -> float:
        """The records every SB3 algorithm writes: rollout/ep_rew_mean, rollout/success_rate, time/time_elapsed, time/total_timesteps.

        Returns the seconds since learn() started (for the agent's own rates).
        """
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", float(np.mean([info["r"] for info in self.ep_info_buffer])))
        if self.ep_success_buffer:
            self.logger.record("rollout/success_rate", float(np.mean(self.ep_success_buffer)))
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        return elapsed

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return [], []  # save/load are the agent's own: nothing for SB3's pickling save
