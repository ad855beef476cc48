"""The algorithm registry: SB3 baselines, this project's agents, and third-party plugins.

Every algorithm is an `AlgoSpec`: a name, the class to import (lazily, as a
`"module:Class"` string, so a missing or broken agent never breaks the zoo), and how the
zoo constructs, saves and loads it. Built-in entries are in `BUILTIN`; other packages add
theirs through the entry-point group `smc_gym.algorithms` (see `docs/zoo.md`):

    [project.entry-points."smc_gym.algorithms"]
    my_algo = "my_package.zoo_plugin:SPEC"     # an AlgoSpec, a dict of its fields, or a class

`register(spec)` adds one at run time (tests, notebooks).
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import inspect
import os
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

ENTRY_POINT_GROUP = "smc_gym.algorithms"
HYPERPARAMS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "hyperparams")


@dataclass(frozen=True)
class AlgoSpec:
    """How the zoo builds, trains, saves and loads one algorithm.

    Attributes:
        name: the id used on the command line (`--algo NAME`).
        target: the class, or `"module:Class"` imported on first use.
        takes_policy: SB3 style `Class(policy, env, ...)` if True, else `Class(env, ...)`.
        default_policy: the policy used when the hyperparameters name none.
        single_env: the algorithm trains on one plain `gymnasium.Env` (n_envs is 1,
            no VecNormalize) instead of an SB3 `VecEnv`.
        baseline: a baseline (the report's "best baseline" is chosen among these).
        model_suffixes: file suffixes `save(path)` may add; `model_file` looks for them.
        load_with_suffix: `Class.load` gets the file found by `model_file` (SB3) if True,
            else the path without suffix (as given to `save`).
        hyperparams_file: the YAML file keyed by env id (default `zoo/hyperparams/<name>.yml`).
        description: one line for `smc-zoo list`.
        make: optional factory `make(env, seed=..., verbose=..., **hyperparams) -> model`
            replacing the default construction (the hyperparameters' `policy` is not passed).
        load: optional loader `load(path, env) -> model` replacing `Class.load(path, env=env)`.
    """

    name: str
    target: Any
    takes_policy: bool = True
    default_policy: str = "MlpPolicy"
    single_env: bool = False
    baseline: bool = False
    model_suffixes: tuple[str, ...] = (".zip",)
    load_with_suffix: bool = True
    hyperparams_file: str | None = None
    description: str = ""
    make: Callable[..., Any] | None = field(default=None, compare=False)
    load: Callable[..., Any] | None = field(default=None, compare=False)

    def load_class(self) -> type:
        """The algorithm class (imports it if `target` is a string)."""
        if not isinstance(self.target, str):
            return self.target
        module_name, _, attr = self.target.partition(":")
        if not attr:
            raise ValueError(f"algorithm {self.name!r}: target {self.target!r} must be 'module:Class'")
        return getattr(importlib.import_module(module_name), attr)

    def availability(self) -> tuple[bool, str]:
        """(True, "") if the class imports, else (False, the import error)."""
        try:
            self.load_class()
        except Exception as error:  # noqa: BLE001 - any import failure makes it unavailable
            return False, f"{type(error).__name__}: {error}"
        return True, ""

    def target_name(self) -> str:
        if isinstance(self.target, str):
            return self.target
        return f"{self.target.__module__}:{self.target.__qualname__}"

    def hyperparams_path(self) -> str:
        return self.hyperparams_file or os.path.join(HYPERPARAMS_DIR, f"{self.name}.yml")

    def model_file(self, path: str) -> str | None:
        """The file `save(path)` wrote (path given without suffix), or None if there is none."""
        for suffix in self.model_suffixes:
            if os.path.isfile(path + suffix):
                return path + suffix
        return None

    def create(self, env: Any, seed: int | None, verbose: int, hyperparams: dict[str, Any], policy: str | None = None) -> Any:
        """Construct the model on `env` with the processed hyperparameters."""
        if self.make is not None:
            return self.make(env, seed=seed, verbose=verbose, **hyperparams)
        cls = self.load_class()
        if self.takes_policy:
            return cls(policy or self.default_policy, env, seed=seed, verbose=verbose, **hyperparams)
        return cls(env, seed=seed, verbose=verbose, **hyperparams)

    def load_model(self, path: str, env: Any = None) -> Any:
        """Load a model saved at `path` (without suffix)."""
        if self.load is not None:
            return self.load(path, env=env)
        if self.load_with_suffix:
            found = self.model_file(path)
            if found is None:
                raise FileNotFoundError(f"no model at {path} (suffixes {', '.join(self.model_suffixes)})")
            path = found
        return self.load_class().load(path, env=env)

    def accepted_hyperparams(self) -> list[str] | None:
        """The keyword arguments the constructor accepts, or None if it takes **kwargs."""
        if self.make is not None:
            return None
        try:
            parameters = inspect.signature(self.load_class().__init__).parameters
        except (TypeError, ValueError, ImportError):
            return None
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
            return None
        excluded = {"self", "policy", "env", "seed", "verbose"}
        return sorted(name for name in parameters if name not in excluded)

    def hyperparam_hints(self) -> dict[str, Any]:
        """The constructor's annotations by argument name ({} with a `make` factory): the types values are checked against."""
        if self.make is not None:
            return {}
        from zoo.hyperparams import signature_hints

        try:
            return signature_hints(self.load_class())
        except ImportError:
            return {}


def _sb3(name: str, cls: str, description: str) -> AlgoSpec:
    return AlgoSpec(name=name, target=f"stable_baselines3:{cls}", baseline=True, description=description)


BUILTIN: tuple[AlgoSpec, ...] = (
    _sb3("a2c", "A2C", "Stable-Baselines3 A2C (baseline)"),
    _sb3("ppo", "PPO", "Stable-Baselines3 PPO (baseline)"),
    _sb3("sac", "SAC", "Stable-Baselines3 SAC (baseline)"),
    _sb3("td3", "TD3", "Stable-Baselines3 TD3 (baseline)"),
    AlgoSpec(
        name="her",
        target="stable_baselines3:SAC",
        baseline=True,
        default_policy="MultiInputPolicy",
        description="Stable-Baselines3 SAC + HerReplayBuffer on goal observations (obs_mode=goal; baseline)",
    ),
    AlgoSpec(
        name="gp_mpc",
        target="smc_agents.gp_mpc:GPMPC",
        takes_policy=False,
        single_env=True,
        model_suffixes=(".npz", ".zip"),
        load_with_suffix=False,
        description="GP-MPC: incremental GP forward model + planning (thesis ch. 3)",
    ),
    AlgoSpec(
        name="gp_q",
        target="smc_agents.gp_q:GPQ",
        takes_policy=False,
        single_env=True,
        model_suffixes=(".npz",),
        load_with_suffix=False,
        description="GP-Q: GP Q-function trained on GP-model imagination, uncertainty-penalised actions (thesis 3.3; in progress: see docs/agents/gp_q.md)",
    ),
    AlgoSpec(
        name="dppt",
        target="smc_agents.dppt:DeepPredictivePolicy",
        takes_policy=False,
        single_env=True,
        model_suffixes=(".pt",),
        load_with_suffix=False,
        description="DPPT: deep predictive policy, image -> latent action -> whole trajectory, policy search on bandits (thesis ch. 4, paper E)",
    ),
    AlgoSpec(
        name="em_grl",
        target="smc_agents.em_guided_rl:EMGuidedRL",
        takes_policy=False,
        single_env=True,
        model_suffixes=(".pt",),
        load_with_suffix=False,
        description="EM guided RL: a variational policy on the true state guides an image policy by supervised M-steps (thesis 4.4, paper F)",
    ),
)

_REGISTRY: dict[str, AlgoSpec] = {}
_PLUGIN_ERRORS: dict[str, str] = {}
_LOADED = False


def _spec_from_entry_point(name: str, obj: Any) -> AlgoSpec:
    """An AlgoSpec from what an entry point points at: an AlgoSpec, a dict or a class."""
    if isinstance(obj, AlgoSpec):
        return obj if obj.name == name else dataclasses.replace(obj, name=name)
    if isinstance(obj, dict):
        return AlgoSpec(**{"name": name, **obj})
    if inspect.isclass(obj):
        try:
            first = next(iter(p for p in inspect.signature(obj.__init__).parameters if p != "self"))
        except (StopIteration, TypeError, ValueError):
            first = ""
        return AlgoSpec(name=name, target=obj, takes_policy=first == "policy", description=obj.__doc__.strip().splitlines()[0] if obj.__doc__ else "")
    raise TypeError(f"entry point {name!r} must give an AlgoSpec, a dict of AlgoSpec fields or a class, got {type(obj).__name__}")


def _load() -> None:
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    for spec in BUILTIN:
        _REGISTRY.setdefault(spec.name, spec)
    for entry_point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if entry_point.name in _REGISTRY:
            warnings.warn(f"entry point {entry_point.name!r} ({entry_point.value}) ignored: the name is taken", stacklevel=2)
            continue
        try:
            _REGISTRY[entry_point.name] = _spec_from_entry_point(entry_point.name, entry_point.load())
        except Exception as error:  # noqa: BLE001 - a broken plugin is listed, not fatal
            _PLUGIN_ERRORS[entry_point.name] = f"{type(error).__name__}: {error}"


def reload() -> None:
    """Forget run-time registrations and read the entry points again."""
    global _LOADED
    _REGISTRY.clear()
    _PLUGIN_ERRORS.clear()
    _LOADED = False
    _load()


def register(spec: AlgoSpec, overwrite: bool = False) -> None:
    """Add an algorithm at run time."""
    _load()
    if spec.name in _REGISTRY and not overwrite:
        raise ValueError(f"algorithm {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec


def unregister(name: str) -> None:
    _load()
    _REGISTRY.pop(name, None)


def names() -> list[str]:
    """Every registered algorithm name (available or not), plugins whose entry point failed included."""
    _load()
    return sorted(set(_REGISTRY) | set(_PLUGIN_ERRORS))


def get(name: str) -> AlgoSpec:
    """The spec of `name`; a ValueError naming the accepted values otherwise."""
    _load()
    if name in _PLUGIN_ERRORS:
        raise ValueError(f"algorithm {name!r} comes from an entry point that failed to load: {_PLUGIN_ERRORS[name]}")
    if name not in _REGISTRY:
        raise ValueError(f"unknown algorithm {name!r}; accepted: {', '.join(names())}")
    return _REGISTRY[name]


def get_available(name: str) -> AlgoSpec:
    """The spec of `name`, checked importable; a ValueError with the import error otherwise."""
    spec = get(name)
    ok, reason = spec.availability()
    if not ok:
        raise ValueError(f"algorithm {name!r} is registered but unavailable ({spec.target_name()}): {reason}")
    return spec


def table() -> list[dict[str, str]]:
    """One row per algorithm for `smc-zoo list`: name, kind, target, status."""
    _load()
    rows = []
    for name in names():
        if name in _PLUGIN_ERRORS:
            rows.append({"name": name, "kind": "plugin", "target": "?", "status": f"unavailable ({_PLUGIN_ERRORS[name]})", "description": ""})
            continue
        spec = _REGISTRY[name]
        ok, reason = spec.availability()
        rows.append({
            "name": name,
            "kind": "baseline" if spec.baseline else "agent",
            "target": spec.target_name(),
            "status": "available" if ok else f"unavailable ({reason})",
            "description": spec.description,
        })
    return rows
