"""Hyperparameter files and `key:value` arguments, read the rl-baselines3-zoo way, but safely.

`zoo/hyperparams/<algo>.yml` maps an env id (or `default`) to a mapping of hyperparameters.
The zoo consumes its own keys (`ZOO_KEYS`: `n_timesteps`, `n_envs`, `normalize`,
`env_kwargs`, `policy`, `noise_type`, `noise_std`) and passes the rest to the algorithm's
constructor, after turning schedule strings (`lin_3e-4`) into SB3 schedules and named
torch classes (`activation_fn: nn.ReLU`) into classes. YAML is read with `yaml.safe_load`;
the Python-looking strings rl-baselines3-zoo `eval`s (`"dict(net_arch=[64, 64])"`) are
parsed as literals here, never executed.
"""

from __future__ import annotations

import ast
import copy
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

ZOO_KEYS = ("n_timesteps", "n_envs", "normalize", "env_kwargs", "policy", "noise_type", "noise_std")
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
CLASS_KEYS = {"activation_fn": "torch.nn", "optimizer_class": "torch.optim"}
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")


class HyperparamsError(ValueError):
    """A hyperparameter file or argument that cannot be used."""


def parse_value(text: str) -> Any:
    """A command-line value: YAML scalars/lists/mappings; '1e-3' becomes a float."""
    try:
        value = yaml.safe_load(text) if text != "" else None
    except yaml.YAMLError as error:
        raise HyperparamsError(f"cannot parse value {text!r}: {error}") from error
    if isinstance(value, str):
        try:
            return float(value) if any(c in value for c in ".eE") else int(value)
        except ValueError:
            return value
    return value


def parse_kv(items: list[str] | None, option: str) -> dict[str, Any]:
    """Parse `["key:value", ...]` (as rl-baselines3-zoo's `--hyperparams` / `--env-kwargs`)."""
    result: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition(":")
        key = key.strip()
        if not sep or not key or not key.isidentifier():
            raise HyperparamsError(
                f"{option}: malformed item {item!r}; expected key:value with a Python identifier as key, "
                f"e.g. {option} learning_rate:0.001 policy_kwargs:'{{net_arch: [64, 64]}}'"
            )
        result[key] = parse_value(value)
    return result


def safe_literal(text: str) -> Any:
    """Evaluate a Python literal, `dict(...)` calls and dotted names (kept as strings), without eval."""

    def convert(node: ast.AST) -> Any:
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, (ast.List, ast.Tuple)):
            items = [convert(e) for e in node.elts]
            return items if isinstance(node, ast.List) else tuple(items)
        if isinstance(node, ast.Dict):
            return {convert(k): convert(v) for k, v in zip(node.keys, node.values)}
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
            return {kw.arg: convert(kw.value) for kw in node.keywords}
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            value = convert(node.operand)
            return -value if isinstance(node.op, ast.USub) else value
        if isinstance(node, (ast.Name, ast.Attribute)):
            return ast.unparse(node)  # a class name such as nn.ReLU, resolved later
        raise HyperparamsError(f"only literals, dict(...) and class names are accepted, not {ast.unparse(node)!r} in {text!r}")

    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as error:
        raise HyperparamsError(f"cannot parse {text!r}: {error}") from error
    return convert(tree.body)


def load_file(path: str) -> dict[str, Any]:
    """Read a hyperparameter file with the safe loader; {} if it does not exist."""
    if not os.path.exists(path):
        return {}
    with open(path) as handle:
        try:
            data = yaml.safe_load(handle) or {}
        except yaml.YAMLError as error:
            raise HyperparamsError(f"{path}: not valid (safe) YAML: {error}") from error
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise HyperparamsError(f"{path}: expected a mapping of env id -> mapping of hyperparameters")
    return data


def get_hyperparams(path: str, env_id: str, overrides: dict[str, Any] | None = None) -> tuple[dict[str, Any], str]:
    """The hyperparameters for `env_id` (else `default`) with `overrides` on top, and which entry was used."""
    data = load_file(path)
    if env_id in data:
        entry = env_id
    elif "default" in data:
        entry = "default"
    else:
        entry = "none"
    hyperparams = copy.deepcopy(data.get(entry, {}))
    overrides = dict(overrides or {})
    if isinstance(overrides.get("env_kwargs"), dict) and isinstance(hyperparams.get("env_kwargs"), dict):
        overrides["env_kwargs"] = {**hyperparams["env_kwargs"], **overrides["env_kwargs"]}
    hyperparams.update(overrides)
    return hyperparams, entry


def linear_schedule(initial: float):
    """rl-baselines3-zoo's `lin_<value>`: from `initial` down to 0 over training."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    schedule.initial_value = initial  # type: ignore[attr-defined]
    return schedule


def _resolve_class(name: str, module_name: str) -> type:
    import importlib

    module = importlib.import_module(module_name)
    short = name.split(".")[-1]
    for attr in (short, short.capitalize()):
        if hasattr(module, attr) and isinstance(getattr(module, attr), type):
            return getattr(module, attr)
    lowered = {a.lower(): a for a in dir(module)}
    if short.lower() in lowered and isinstance(getattr(module, lowered[short.lower()]), type):
        return getattr(module, lowered[short.lower()])
    raise HyperparamsError(f"unknown class {name!r}: expected a class of {module_name} (e.g. nn.ReLU, nn.Tanh)")


def _as_mapping(value: Any, key: str) -> dict[str, Any]:
    if isinstance(value, str):
        value = safe_literal(value)
    if not isinstance(value, dict):
        raise HyperparamsError(f"{key} must be a mapping, got {value!r}")
    return value


@dataclass
class ZooConfig:
    """Processed hyperparameters: what the zoo consumes, and what goes to the algorithm."""

    n_timesteps: int | None
    n_envs: int
    normalize: dict[str, Any] | None
    env_kwargs: dict[str, Any]
    policy: str | None
    algo_kwargs: dict[str, Any] = field(default_factory=dict)


def preprocess(hyperparams: dict[str, Any], action_shape: tuple[int, ...] | None = None) -> ZooConfig:
    """Split and convert hyperparameters (see the module docstring)."""
    hp = copy.deepcopy(hyperparams)
    n_timesteps = hp.pop("n_timesteps", None)
    if n_timesteps is not None:
        n_timesteps = int(float(n_timesteps))
    n_envs = int(hp.pop("n_envs", 1))
    if n_envs < 1:
        raise HyperparamsError(f"n_envs must be >= 1, got {n_envs}")
    normalize = hp.pop("normalize", False)
    if isinstance(normalize, str) and normalize.strip().lower() not in ("true", "false"):
        normalize = safe_literal(normalize)
    if isinstance(normalize, str):
        normalize = normalize.strip().lower() == "true"
    if normalize is True:
        normalize = {}
    elif normalize is False or normalize is None:
        normalize = None
    elif not isinstance(normalize, dict):
        raise HyperparamsError(f"normalize must be true/false or a mapping of VecNormalize arguments, got {normalize!r}")
    if normalize is not None and "gamma" in hp and "gamma" not in normalize:
        normalize = {**normalize, "gamma": hp["gamma"]}
    env_kwargs = hp.pop("env_kwargs", None) or {}
    env_kwargs = _as_mapping(env_kwargs, "env_kwargs")
    policy = hp.pop("policy", None)
    noise_type, noise_std = hp.pop("noise_type", None), hp.pop("noise_std", None)

    for key in SCHEDULE_KEYS:
        value = hp.get(key)
        if isinstance(value, str):
            if not value.startswith("lin_"):
                raise HyperparamsError(f"{key}: {value!r} is not a number or a schedule 'lin_<initial value>'")
            hp[key] = linear_schedule(float(value[4:]))
    if "policy_kwargs" in hp:
        policy_kwargs = _as_mapping(hp["policy_kwargs"], "policy_kwargs")
        for key, module_name in CLASS_KEYS.items():
            if isinstance(policy_kwargs.get(key), str):
                policy_kwargs[key] = _resolve_class(policy_kwargs[key], module_name)
        hp["policy_kwargs"] = policy_kwargs
    for key in ("replay_buffer_kwargs",):
        if key in hp:
            hp[key] = _as_mapping(hp[key], key)
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    if noise_type is not None:
        if noise_type not in NOISE_TYPES:
            raise HyperparamsError(f"noise_type {noise_type!r} not accepted; accepted: {NOISE_TYPES}")
        if action_shape is None:
            raise HyperparamsError("noise_type needs a continuous action space")
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        sigma = float(noise_std if noise_std is not None else 0.1) * np.ones(action_shape)
        noise_class = NormalActionNoise if noise_type == "normal" else OrnsteinUhlenbeckActionNoise
        hp["action_noise"] = noise_class(mean=np.zeros(action_shape), sigma=sigma)
    return ZooConfig(n_timesteps=n_timesteps, n_envs=n_envs, normalize=normalize, env_kwargs=env_kwargs, policy=policy, algo_kwargs=hp)


def check_algo_kwargs(algo_kwargs: dict[str, Any], accepted: list[str] | None, algo: str) -> None:
    """Fail at once on a hyperparameter the algorithm's constructor does not take."""
    if accepted is None:
        return
    unknown = sorted(set(algo_kwargs) - set(accepted))
    if unknown:
        raise HyperparamsError(
            f"{algo} does not take hyperparameter(s) {unknown}; accepted: {', '.join(accepted)} "
            f"and the zoo's own keys {', '.join(ZOO_KEYS)}"
        )
