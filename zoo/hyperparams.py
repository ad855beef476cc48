"""Hyperparameter files and `key:value` arguments, read the rl-baselines3-zoo way, but safely.

`zoo/hyperparams/<algo>.yml` maps an env id (or `default`) to a mapping of hyperparameters.
The zoo consumes its own keys (`ZOO_KEYS`: `n_timesteps`, `n_envs`, `normalize`,
`env_kwargs`, `env_wrapper`, `reset_options`, `policy`, `noise_type`, `noise_std`) and passes
the rest to the algorithm's constructor, after turning schedule strings (`lin_3e-4`) into SB3
schedules, named torch classes (`activation_fn: nn.ReLU`) and replay buffers
(`replay_buffer_class: HerReplayBuffer`) into classes, and checking each value against the
type the constructor's signature gives it. YAML is read with `yaml.safe_load`; the
Python-looking strings rl-baselines3-zoo `eval`s (`"dict(net_arch=[64, 64])"`) are parsed as
literals here, never executed, and classes are looked up by name in fixed modules.
"""

from __future__ import annotations

import ast
import collections.abc
import copy
import importlib
import inspect
import os
import sys
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import yaml

ZOO_KEYS = ("n_timesteps", "n_envs", "normalize", "env_kwargs", "env_wrapper", "reset_options", "policy", "noise_type", "noise_std")
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
CLASS_KEYS = {"activation_fn": "torch.nn", "optimizer_class": "torch.optim"}
NOISE_TYPES = ("normal", "ornstein-uhlenbeck")
# classes a hyperparameter may name, looked up by name only (rl-baselines3-zoo imports any name)
REPLAY_BUFFERS = {
    "ReplayBuffer": "stable_baselines3.common.buffers:ReplayBuffer",
    "DictReplayBuffer": "stable_baselines3.common.buffers:DictReplayBuffer",
    "HerReplayBuffer": "stable_baselines3.her.her_replay_buffer:HerReplayBuffer",
}
# packages whose gymnasium.Wrapper subclasses `env_wrapper` may import; any other module must
# already be imported (by --gym-packages or a `module:EnvId` env id) before it is accepted
WRAPPER_PACKAGES = ("gymnasium", "smc_envs", "stable_baselines3", "sb3_contrib")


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
    for key in ("env_kwargs", "reset_options"):  # mappings merge, key by key
        if isinstance(overrides.get(key), dict) and isinstance(hyperparams.get(key), dict):
            overrides[key] = {**hyperparams[key], **overrides[key]}
    hyperparams.update(overrides)
    return hyperparams, entry


def linear_schedule(initial: float):
    """rl-baselines3-zoo's `lin_<value>`: from `initial` down to 0 over training."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    schedule.initial_value = initial  # type: ignore[attr-defined]
    return schedule


def _resolve_class(name: str, module_name: str) -> type:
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


def _import_target(target: str) -> Any:
    module_name, _, attr = target.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def _replay_buffer_class(value: Any, key: str) -> type:
    """`replay_buffer_class: HerReplayBuffer` (or the class itself): one of REPLAY_BUFFERS."""
    if isinstance(value, type):
        return value
    short = str(value).split(".")[-1]
    if short not in REPLAY_BUFFERS:
        raise HyperparamsError(f"{key}: {value!r} is not accepted; accepted: {', '.join(REPLAY_BUFFERS)}")
    return _import_target(REPLAY_BUFFERS[short])


def _wrapper_class(name: str) -> type:
    """A gymnasium.Wrapper subclass named "module.Class" (or "module:Class"), imported only from WRAPPER_PACKAGES."""
    import gymnasium as gym

    module_name, sep, attr = name.partition(":") if ":" in name else name.rpartition(".")
    if not sep or not module_name or not attr:
        raise HyperparamsError(f"env_wrapper: {name!r} is not a 'module.Class' name, e.g. smc_envs.PersistentResetOptions")
    if module_name.split(".")[0] not in WRAPPER_PACKAGES and module_name not in sys.modules:
        raise HyperparamsError(f"env_wrapper: module {module_name!r} is not accepted: wrappers come from {', '.join(WRAPPER_PACKAGES)}, "
                               "or from a module imported first with --gym-packages")
    try:
        cls = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as error:
        raise HyperparamsError(f"env_wrapper: cannot import {name!r}: {error}") from error
    if not (isinstance(cls, type) and issubclass(cls, gym.Wrapper)):
        raise HyperparamsError(f"env_wrapper: {name!r} is not a gymnasium.Wrapper subclass")
    return cls


def parse_env_wrapper(value: Any) -> list[tuple[type, dict[str, Any]]]:
    """rl-baselines3-zoo's `env_wrapper`: "module.Class", {"module.Class": {kwargs}}, or a list of those (applied in order)."""
    if value is None:
        return []
    items = value if isinstance(value, list) else [value]
    wrappers = []
    for item in items:
        if isinstance(item, str):
            wrappers.append((_wrapper_class(item), {}))
        elif isinstance(item, dict) and len(item) == 1:
            (name, kwargs), = item.items()
            if not isinstance(kwargs, dict) and kwargs is not None:
                raise HyperparamsError(f"env_wrapper: the arguments of {name!r} must be a mapping, got {kwargs!r}")
            wrappers.append((_wrapper_class(str(name)), dict(kwargs or {})))
        else:
            raise HyperparamsError(f"env_wrapper: expected 'module.Class' or {{'module.Class': {{kwargs}}}}, got {item!r}")
    return wrappers


@dataclass
class EnvSettings:
    """How the zoo builds each env of a run: gym.make(id, **env_kwargs), then the reset options, then the wrappers."""

    env_kwargs: dict[str, Any] = field(default_factory=dict)
    reset_options: dict[str, Any] = field(default_factory=dict)
    wrappers: list[tuple[type, dict[str, Any]]] = field(default_factory=list)

    def wrap(self, env: Any) -> Any:
        """Apply the persistent reset options (smc_envs.PersistentResetOptions) and the env_wrapper list to a made env."""
        if self.reset_options:
            from smc_envs import PersistentResetOptions

            env = PersistentResetOptions(env, self.reset_options)
        for cls, kwargs in self.wrappers:
            env = cls(env, **kwargs)
        return env


def env_settings(hyperparams: dict[str, Any]) -> EnvSettings:
    """The env part of a hyperparameter entry (`env_kwargs`, `reset_options`, `env_wrapper`), checked."""
    env_kwargs = _as_mapping(hyperparams.get("env_kwargs") or {}, "env_kwargs")
    reset_options = _as_mapping(hyperparams.get("reset_options") or {}, "reset_options")
    return EnvSettings(env_kwargs, reset_options, parse_env_wrapper(hyperparams.get("env_wrapper")))


@dataclass
class ZooConfig:
    """Processed hyperparameters: what the zoo consumes, and what goes to the algorithm."""

    n_timesteps: int | None
    n_envs: int
    normalize: dict[str, Any] | None
    env_kwargs: dict[str, Any]
    policy: str | None
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    env: EnvSettings = field(default_factory=EnvSettings)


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
    env = env_settings(hp)
    for key in ("env_kwargs", "reset_options", "env_wrapper"):
        hp.pop(key, None)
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
    if hp.get("replay_buffer_class") is not None:
        hp["replay_buffer_class"] = _replay_buffer_class(hp["replay_buffer_class"], "replay_buffer_class")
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
    return ZooConfig(n_timesteps=n_timesteps, n_envs=n_envs, normalize=normalize, env_kwargs=env.env_kwargs, policy=policy,
                     algo_kwargs=hp, env=env)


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


_SIMPLE_TYPES = {"int": int, "float": float, "bool": bool, "str": str, "None": type(None)}


def _hint_parts(hint: Any) -> list[Any] | None:
    """The alternatives of a type hint (a class, a Union, or a string such as 'int | None'); None if unknown."""
    if hint is inspect.Parameter.empty or hint is Any:
        return None
    if isinstance(hint, str):
        parts = [part.strip() for part in hint.split("|")]
        return [_SIMPLE_TYPES.get(part, Any) for part in parts]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return list(typing.get_args(hint))
    return [hint]


def _matches(value: Any, part: Any) -> bool:
    """Whether `value` is acceptable for one alternative of a type hint (unknown alternatives accept anything)."""
    origin = typing.get_origin(part) or part
    if part is Any or isinstance(part, (str, typing.ForwardRef)):
        return True
    if part is type(None):
        return value is None
    if part is bool:
        return isinstance(value, bool)
    if part is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if part is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if part is str:
        return isinstance(value, str)
    if origin is collections.abc.Callable:
        return callable(value)
    if origin is type:
        return isinstance(value, type)
    if isinstance(origin, type):
        return isinstance(value, origin)
    return True


def _hint_text(hint: Any) -> str:
    if isinstance(hint, str):
        return hint
    if isinstance(hint, type):
        return hint.__name__
    return str(hint).replace("typing.", "").replace("collections.abc.", "")


def check_algo_types(algo_kwargs: dict[str, Any], hints: dict[str, Any], algo: str) -> dict[str, Any]:
    """Check each value against the constructor's annotation of that argument (int, float, bool, str, ...).

    Returns the kwargs with integral floats given for int arguments (1e3) turned into ints;
    raises a HyperparamsError naming the key and the expected type otherwise. Arguments
    without a usable annotation are not checked.
    """
    checked = dict(algo_kwargs)
    for key, value in algo_kwargs.items():
        parts = _hint_parts(hints.get(key, inspect.Parameter.empty))
        if parts is None or any(_matches(value, part) for part in parts):
            continue
        if int in parts and isinstance(value, float) and value.is_integer():
            checked[key] = int(value)
            continue
        raise HyperparamsError(f"{algo} hyperparameter {key}: expected {_hint_text(hints[key])} (the constructor's signature), "
                               f"got {value!r} ({type(value).__name__})")
    return checked


def signature_hints(cls: type | Callable[..., Any]) -> dict[str, Any]:
    """The constructor's parameter annotations, as objects or strings (never evaluated)."""
    try:
        parameters = inspect.signature(cls.__init__ if isinstance(cls, type) else cls).parameters
    except (TypeError, ValueError):
        return {}
    return {name: p.annotation for name, p in parameters.items()}
