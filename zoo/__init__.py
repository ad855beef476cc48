"""The zoo: train, evaluate and compare agents against Stable-Baselines3 baselines.

    smc-zoo list | train | evaluate | compare | adapt | report | plot | tune | bench     (or python -m zoo ...)

- `zoo.registry`: the algorithms (SB3 PPO/SAC/TD3/A2C, GP-MPC, entry-point plugins);
- `zoo.hyperparams` and `zoo/hyperparams/<algo>.yml`: hyperparameters keyed by env id;
- `zoo.train`: one run in the rl-baselines3-zoo layout, and evaluation of a trained one;
- `zoo.compare`: algorithms x envs x seeds, resumable, locally or on Ray;
- `zoo.adapt`: the adaptation experiment (nominal, then under a perturbation) and its report;
- `zoo.report` and `zoo.stats`: learning curves, data to threshold, IQM, the markdown report;
- `zoo.tune`: Optuna searches; `zoo.video`: `evaluate --video`;
- `zoo.main_job`: the README's main job (GP-MPC against SAC); `zoo.demo`: the env demo.

See docs/zoo.md.
"""

EVAL_SEED_OFFSET = 10_000  # evaluation episodes use seed + this by default (the same for every algorithm)
EVAL_OFF = -1  # --eval-freq -1: no evaluation during or after training (rl-baselines3-zoo's -1)


def plural(count: int, word: str, words: str | None = None) -> str:
    """'1 run', '2 runs' (`words` for irregular plurals)."""
    return f"{count} {word if count == 1 else (words or word + 's')}"
