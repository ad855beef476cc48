"""`smc-zoo adapt`: the adaptation experiment. Train nominal for N episodes, then keep training the
same agent for M more episodes under a perturbation (paper C: a payload, a weak motor, ...).

Learning is never reset: it is one `learn` call on one training env, so the model, its data
(replay buffer, GP data set), optimiser, learning-rate schedule and normalisation statistics
carry across the change. Only the env's resets change: `PerturbAfterEpisodes` adds the
perturbation to the reset options of every episode that starts after N training episodes
have finished: on its one training env (n_envs 1), episodes 1..N are nominal and N+1..N+M
perturbed. Training stops once N+M episodes have finished.

A run lives in `LOGDIR/adapt/ALGO/ENV_seedS/`:

    episodes.csv          one row per training episode (see EPISODE_COLUMNS)
    run.json              status, settings, episode counts, the summary of the change (see `summarise`)
    ENV.zip               the final model (GP-MPC: ENV.npz); 0.monitor.csv, ENV/config.yml, ENV/command.txt as in train

and `LOGDIR/adapt/report.md` (with `report.json` and `plots/*.png`) shows every finished
experiment under `LOGDIR/adapt`: return and success against training episodes across the change.
"""

from __future__ import annotations

import csv
import datetime
import glob
import json
import os
import shlex
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

from zoo import EVAL_OFF, plural
from zoo.envs import env_name, info_keywords, make_env, make_train_env
from zoo.hyperparams import EnvSettings, HyperparamsError
from zoo.train import RUN_FILE, Resolved, RunSpec, close_envs, read_run, record_failure, resolve, versions, write_json, write_run_files

ADAPT_DIR = "adapt"
EPISODES_FILE = "episodes.csv"
PERTURBED_KEY = "adapt_perturbed"  # the info key PerturbAfterEpisodes adds: did this episode's reset carry the perturbation
# episodes.csv columns, in this order where present: `perturbed` is the schedule's word (the reset carried the
# perturbation), `perturbation_active` the env's (info at the episode's end); `rule_*` are the agent's data-rule
# firings during the episode (GP-MPC); `safety_interventions` where the env counts them (BallBalance)
EPISODE_COLUMNS = ("episode", "timesteps", "return", "length", "perturbed", "perturbation_active", "is_success", "task_error",
                   "safety_interventions")
WINDOW = 5  # episodes averaged on each side of the change in the summary (fewer if a phase is shorter)


@dataclass
class AdaptSpec:
    """Everything that defines an adaptation run's numbers (the key reruns resume by)."""

    algo: str
    env: str
    perturbation: dict[str, Any]
    nominal_episodes: int
    perturbed_episodes: int
    seed: int = 0
    hyperparams: dict[str, Any] = field(default_factory=dict)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    reset_options: dict[str, Any] = field(default_factory=dict)

    def key(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self), sort_keys=True, default=str))

    def command(self) -> str:
        """The `smc-zoo adapt` command that reproduces this run (this seed only)."""

        def items(values: dict[str, Any]) -> list[str]:
            return [f"{k}:{yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}" for k, v in values.items()]

        parts = ["smc-zoo", "adapt", "--algo", self.algo, "--env", self.env, "--perturbation", *items(self.perturbation),
                 "--nominal-episodes", str(self.nominal_episodes), "--perturbed-episodes", str(self.perturbed_episodes),
                 "--seeds", "1", "--seed-offset", str(self.seed)]
        for option, values in (("--hyperparams", self.hyperparams), ("--env-kwargs", self.env_kwargs),
                               ("--reset-options", self.reset_options)):
            if values:
                parts += [option, *items(values)]
        return " ".join(shlex.quote(p) for p in parts)


@dataclass
class PerturbationSchedule:
    """A run's change: the perturbation due after `after_episodes` finished training episodes, and the episodes finished so far."""

    after_episodes: int
    options: dict[str, Any]
    finished: int = 0


class PerturbAfterEpisodes(gym.Wrapper):
    """Lay `schedule.options` over the reset options of every episode that starts after `schedule.after_episodes`
    episodes have finished, and say so in `info["adapt_perturbed"]` (reset and step)."""

    def __init__(self, env: gym.Env, schedule: PerturbationSchedule) -> None:
        super().__init__(env)
        self.schedule = schedule
        self.perturbed = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        self.perturbed = self.schedule.finished >= self.schedule.after_episodes
        merged = {**(self.schedule.options if self.perturbed else {}), **(options or {})}
        obs, info = self.env.reset(seed=seed, options=merged or None)
        return obs, {**info, PERTURBED_KEY: self.perturbed}

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            self.schedule.finished += 1
        return obs, reward, terminated, truncated, {**info, PERTURBED_KEY: self.perturbed}


@dataclass
class Plan:
    """Checked adaptation runs (one per seed) with their resolved settings and the training budget bound."""

    specs: list[AdaptSpec]
    resolved: Resolved
    episode_steps: int

    def max_timesteps(self) -> int:
        """The learn budget: enough steps for N+M episodes (training stops when N+M episodes have finished)."""
        spec = self.specs[0]
        return (spec.nominal_episodes + spec.perturbed_episodes) * self.episode_steps


def check_perturbation(env_id: str, settings: EnvSettings, perturbation: dict[str, Any]) -> int:
    """Make the env once and reset it under the perturbation: the episode length; HyperparamsError if refused."""
    if not perturbation:
        raise HyperparamsError("--perturbation needs at least one KEY:VALUE item, e.g. payload_mass:0.5")
    env = make_env(env_id, settings)
    try:
        known = getattr(env.unwrapped, "perturbations", None)
        if isinstance(known, dict):
            unknown = sorted(set(perturbation) - set(known))
            if unknown:
                raise HyperparamsError(f"--perturbation: {', '.join(map(repr, unknown))} is not a perturbation of {env_id}; "
                                       f"accepted: {', '.join(sorted(known))}")
        try:
            env.reset(seed=0, options=perturbation)
        except Exception as error:  # noqa: BLE001 - any refusal of the env is the user's argument
            raise HyperparamsError(f"--perturbation {perturbation}: {env_id} refuses it: {type(error).__name__}: {error}") from error
        steps = env.spec.max_episode_steps if env.spec is not None else None
    finally:
        env.close()
    if not steps:
        raise HyperparamsError(f"{env_id} has no max_episode_steps: adapt counts episodes and needs a bound on their length")
    return int(steps)


def prepare(specs: list[AdaptSpec]) -> Plan:
    """Check the runs' arguments (the same but for the seed) and resolve their settings; ValueError on anything wrong."""
    first = specs[0]
    for name in ("nominal_episodes", "perturbed_episodes"):
        value = getattr(first, name)
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise HyperparamsError(f"--{name.replace('_', '-')} must be a positive number of episodes, got {value!r}")
    run = RunSpec(algo=first.algo, env=first.env, seed=first.seed, n_timesteps=1, eval_freq=EVAL_OFF, hyperparams=first.hyperparams,
                  env_kwargs=first.env_kwargs, reset_options=first.reset_options)
    resolved = resolve(run)
    if resolved.config.n_envs != 1:
        raise HyperparamsError(f"adapt counts the episodes of one training env, so that episodes 1..N are nominal and N+1..N+M "
                               f"perturbed; {first.algo}'s '{resolved.entry}' entry has n_envs {resolved.config.n_envs}: "
                               "pass --hyperparams n_envs:1")
    specs = [replace(spec, env=resolved.run.env) for spec in specs]
    steps = check_perturbation(resolved.run.env, resolved.config.env, first.perturbation)
    return Plan(specs, resolved, steps)


def run_dir_of(log_folder: str, spec: AdaptSpec) -> str:
    return os.path.join(log_folder, ADAPT_DIR, spec.algo, f"{env_name(spec.env)}_seed{spec.seed}")


def adapt_one(plan: Plan, spec: AdaptSpec, run_dir: str, log_folder: str = "logs", progress: bool = False, verbose: int = 0,
              num_threads: int = 1) -> dict[str, Any]:
    """Train one adaptation run into `run_dir`; returns its run.json contents. A crash is recorded there, then raised."""
    import torch

    from zoo.callbacks import EpisodeRecorder

    resolved = replace(plan.resolved, run=replace(plan.resolved.run, seed=spec.seed))
    algo_spec, config = resolved.spec, resolved.config
    name = env_name(spec.env)
    os.makedirs(run_dir, exist_ok=True)
    write_run_files(run_dir, spec.env, {k: v for k, v in resolved.hyperparams.items() if k != "n_timesteps"},  # the budget is in episodes
                    {**spec.key(), "max_timesteps": plan.max_timesteps(), "log_folder": log_folder, "num_threads": num_threads,
                     "hyperparams_entry": resolved.entry, "hyperparams_file": algo_spec.hyperparams_path()},
                    spec.command())
    record: dict[str, Any] = {"status": "running", "kind": "adapt", "adapt": spec.key(), "algo": spec.algo, "env": spec.env,
                              "seed": spec.seed, "perturbation": spec.perturbation, "nominal_episodes": spec.nominal_episodes,
                              "perturbed_episodes": spec.perturbed_episodes, "hyperparams_entry": resolved.entry,
                              "baseline": algo_spec.baseline, "versions": versions(),
                              "started_at": datetime.datetime.now().isoformat(timespec="seconds")}
    schedule = PerturbationSchedule(spec.nominal_episodes, dict(spec.perturbation))
    base = config.env
    settings = EnvSettings(base.env_kwargs, base.reset_options, [*base.wrappers, (PerturbAfterEpisodes, {"schedule": schedule})])
    keys = (PERTURBED_KEY,) + info_keywords(spec.env, base.env_kwargs)
    start = time.perf_counter()
    env = None
    try:
        if num_threads > 0:
            torch.set_num_threads(num_threads)
        env, _ = make_train_env(spec.env, settings, config.n_envs, algo_spec.single_env, config.normalize, run_dir)
        model = algo_spec.create(env, seed=spec.seed, verbose=verbose, hyperparams=config.algo_kwargs, policy=config.policy)
        recorder = EpisodeRecorder(spec.nominal_episodes + spec.perturbed_episodes, keys, progress=progress,
                                   desc=f"{spec.algo} {spec.env} seed {spec.seed}")
        model.learn(total_timesteps=plan.max_timesteps(), callback=recorder, progress_bar=False)
        model.save(os.path.join(run_dir, name))
        if config.normalize is not None:
            model.get_vec_normalize_env().save(os.path.join(run_dir, name, "vecnormalize.pkl"))
    except BaseException as error:
        record_failure(run_dir, record, error, start)
        raise
    finally:
        close_envs(env)
    rows = [{("perturbed" if k == PERTURBED_KEY else k): v for k, v in row.items()} for row in recorder.rows]
    write_episodes(os.path.join(run_dir, EPISODES_FILE), rows)
    record.update(status="finished", timesteps=int(model.num_timesteps), episodes=len(rows), wall_time_s=time.perf_counter() - start,
                  summary=summarise(rows), model=os.path.basename(algo_spec.model_file(os.path.join(run_dir, name)) or name),
                  finished_at=datetime.datetime.now().isoformat(timespec="seconds"))
    write_json(os.path.join(run_dir, RUN_FILE), record)
    return {**record, "run_dir": run_dir}


def write_episodes(path: str, rows: list[dict[str, Any]]) -> None:
    """episodes.csv: EPISODE_COLUMNS where present, then the agent's rule counts; empty cells for missing values."""
    present = {key for row in rows for key in row}
    columns = [c for c in EPISODE_COLUMNS if c in present] + sorted(present - set(EPISODE_COLUMNS))
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in columns})
    os.replace(tmp, path)


def read_episodes(path: str) -> list[dict[str, Any]]:
    """episodes.csv back as rows of numbers (booleans as 0/1 floats, empty cells as NaN)."""

    def number(text: str) -> float:
        if text in ("True", "False"):
            return float(text == "True")
        return float(text) if text != "" else float("nan")

    with open(path, newline="") as handle:
        return [{k: number(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def _mean(rows: list[dict[str, Any]], key: str) -> float | None:
    values = [float(row[key]) for row in rows if row.get(key) is not None and np.isfinite(float(row[key]))]
    return float(np.mean(values)) if values else None


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The change in numbers: episodes per phase, mean return and success rate over the last WINDOW nominal, the first
    and the last WINDOW perturbed episodes, the first success after the change, and per phase the totals of the
    agent's data-rule firings (`rule_*`, GP-MPC) and the env's safety interventions, where recorded."""
    nominal = [row for row in rows if not row["perturbed"]]
    perturbed = [row for row in rows if row["perturbed"]]
    window = max(1, min(WINDOW, len(nominal) or 1, len(perturbed) or 1))
    phases = {"last_nominal": nominal[-window:], "first_perturbed": perturbed[:window], "last_perturbed": perturbed[-window:]}
    first_success = next((i for i, row in enumerate(perturbed) if row.get("is_success")), None)
    summary: dict[str, Any] = {
        "nominal_episodes": len(nominal), "perturbed_episodes": len(perturbed), "window": window,
        "first_perturbed_episode": int(perturbed[0]["episode"]) if perturbed else None,
        "change_timesteps": int(nominal[-1]["timesteps"]) if nominal else 0,
        "return": {phase: _mean(group, "return") for phase, group in phases.items()},
        "success_rate": {phase: _mean(group, "is_success") for phase, group in phases.items()},
        "first_success_after_change": None if first_success is None else
        {"perturbed_episode": first_success + 1, "episode": int(perturbed[first_success]["episode"])},
    }
    totals = sorted({key for row in rows for key in row if key.startswith("rule_") or key == "safety_interventions"})
    for key in totals:
        summary[key] = {phase: int(sum(row.get(key) or 0 for row in group)) for phase, group in (("nominal", nominal), ("perturbed", perturbed))}
    return summary


def run_status(run_dir: str, spec: AdaptSpec) -> str:
    """"done" (finished with these settings), "conflict" (finished with other settings) or "todo"."""
    record = read_run(run_dir)
    if record is None or record.get("status") != "finished":
        return "todo"
    return "done" if record.get("adapt") == spec.key() else "conflict"


def run_all(plan: Plan, log_folder: str, overwrite: bool = False, progress: bool = False, verbose: int = 0, num_threads: int = 1,
            command: str | None = None) -> list[dict[str, Any]]:
    """Run the plan's seeds one after another under the lock of LOGDIR/adapt (`command` names the holder), keeping runs
    finished with the same settings; a crash is recorded and the other seeds go on. Returns every run's record."""
    from zoo.compare import LogFolderLock

    folder = os.path.join(log_folder, ADAPT_DIR)
    statuses = {spec.seed: run_status(run_dir_of(log_folder, spec), spec) for spec in plan.specs}
    conflicts = [run_dir_of(log_folder, spec) for spec in plan.specs if statuses[spec.seed] == "conflict"]
    if conflicts and not overwrite:
        raise HyperparamsError(f"{', '.join(conflicts)} hold finished runs made with other settings: use another -f LOGDIR, "
                               "or --overwrite to redo them")
    records = []
    with LogFolderLock(folder, command):
        for spec in plan.specs:
            run_dir = run_dir_of(log_folder, spec)
            if statuses[spec.seed] == "done":
                records.append({**read_run(run_dir), "run_dir": run_dir, "kept": True})
                continue
            if os.path.isdir(run_dir):
                shutil.rmtree(run_dir)  # failed, killed, or made with other settings (--overwrite): redone from scratch
            try:
                records.append(adapt_one(plan, spec, run_dir, log_folder, progress, verbose, num_threads))
            except Exception as error:  # noqa: BLE001 - recorded in the run folder; the other seeds go on
                records.append({**(read_run(run_dir) or {}), "status": "failed", "error": f"{type(error).__name__}: {error}",
                                "run_dir": run_dir, "seed": spec.seed})
    return records


# ---- the report ---------------------------------------------------------------------------------


@dataclass
class AdaptRun:
    """A finished adaptation run: its run.json and episodes."""

    dir: str
    record: dict[str, Any]
    episodes: list[dict[str, float]]

    def column(self, key: str, length: int) -> np.ndarray:
        return np.array([row.get(key, np.nan) for row in self.episodes[:length]], dtype=np.float64)


def load_runs(folder: str) -> list[AdaptRun]:
    """Every finished adaptation run under `folder` (LOGDIR/adapt): FOLDER/ALGO/ENV_seedS/run.json with kind "adapt"."""
    runs = []
    for path in sorted(glob.glob(os.path.join(glob.escape(folder), "*", "*", RUN_FILE))):
        record = read_run(os.path.dirname(path))
        episodes = os.path.join(os.path.dirname(path), EPISODES_FILE)
        if record is None or record.get("kind") != "adapt" or record.get("status") != "finished" or not os.path.exists(episodes):
            continue
        runs.append(AdaptRun(os.path.dirname(path), record, read_episodes(episodes)))
    return runs


def _experiment_key(run: AdaptRun) -> str:
    """Runs of one experiment share env, perturbation, phase lengths, env kwargs and reset options (algorithms and seeds vary)."""
    spec = run.record["adapt"]
    return json.dumps({k: spec[k] for k in ("env", "perturbation", "nominal_episodes", "perturbed_episodes", "env_kwargs",
                                             "reset_options")}, sort_keys=True)


def _curve_label(run: AdaptRun, labels: dict[str, str]) -> str:
    return labels[json.dumps([run.record["algo"], run.record["adapt"]["hyperparams"]], sort_keys=True)]


def analyse(runs: list[AdaptRun]) -> list[dict[str, Any]]:
    """One entry per experiment: its settings, and per algorithm (and hyperparameter overrides) the per-episode curves
    (mean, min and max over seeds) and each seed's summary."""
    experiments = []
    for key in sorted({_experiment_key(run) for run in runs}):
        group = [run for run in runs if _experiment_key(run) == key]
        variants = sorted({json.dumps([run.record["algo"], run.record["adapt"]["hyperparams"]], sort_keys=True) for run in group})
        algos = [json.loads(v)[0] for v in variants]
        labels = {v: (json.loads(v)[0] if algos.count(json.loads(v)[0]) == 1 else f"{json.loads(v)[0]} {json.loads(v)[1]}") for v in variants}
        curves = {}
        for variant in variants:
            members = sorted([run for run in group if json.dumps([run.record["algo"], run.record["adapt"]["hyperparams"]],
                                                                  sort_keys=True) == variant], key=lambda r: r.record["seed"])
            length = min(len(run.episodes) for run in members)
            entry: dict[str, Any] = {"algo": members[0].record["algo"], "hyperparams": members[0].record["adapt"]["hyperparams"],
                                     "seeds": [run.record["seed"] for run in members], "episodes": list(range(1, length + 1)),
                                     "runs": [{"seed": run.record["seed"], "dir": run.dir, "summary": run.record["summary"]} for run in members]}
            for name, column in (("return", "return"), ("success", "is_success")):
                values = np.array([run.column(column, length) for run in members])  # (seeds, episodes)
                entry[name] = {stat: [float(reduce(col)) if np.isfinite(col).any() else None for col in values.T]
                               for stat, reduce in (("mean", np.nanmean), ("min", np.nanmin), ("max", np.nanmax))}
            curves[labels[variant]] = entry
        experiments.append({**json.loads(key), "curves": curves})
    return experiments


def _slug(experiment: dict[str, Any], index: int) -> str:
    perturbation = "_".join(f"{k}-{v}" for k, v in sorted(experiment["perturbation"].items()))
    text = f"{env_name(experiment['env'])}_{perturbation}_after{experiment['nominal_episodes']}"
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in text) + (f"_{index}" if index else "")


def _perturbation_text(perturbation: dict[str, Any]) -> str:
    return ", ".join(f"{k} {v}" for k, v in perturbation.items())


def plot(experiment: dict[str, Any], path: str) -> str:
    """Return and success against training episodes for each algorithm: mean over seeds, min-max band (2+ seeds), the change as a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    cmap = matplotlib.colormaps["tab10"]
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    change = experiment["nominal_episodes"] + 0.5
    for i, (label, curve) in enumerate(experiment["curves"].items()):
        color, n = cmap(i % 10), len(curve["seeds"])
        for ax, name in zip(axes, ("return", "success")):
            mean = np.array([np.nan if v is None else v for v in curve[name]["mean"]], dtype=np.float64)
            ax.plot(curve["episodes"], mean, color=color, marker="o", markersize=3, label=f"{label} ({plural(n, 'seed')})")
            if n >= 2:
                low = np.array([np.nan if v is None else v for v in curve[name]["min"]], dtype=np.float64)
                high = np.array([np.nan if v is None else v for v in curve[name]["max"]], dtype=np.float64)
                ax.fill_between(curve["episodes"], low, high, color=color, alpha=0.2, linewidth=0)
    for ax, ylabel in zip(axes, ("training episode return", "success (fraction of seeds)")):
        ax.axvline(change, color="black", linestyle="--", linewidth=1)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].text(change, 1.0, f"  {_perturbation_text(experiment['perturbation'])} from here", transform=axes[0].get_xaxis_transform(),
                 va="top", fontsize=9)
    axes[1].set_ylim(-0.05, 1.05)
    axes[1].set_xlabel("training episode")
    axes[1].xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    axes[0].legend(loc="best", fontsize=8)
    several = min(len(c["seeds"]) for c in experiment["curves"].values()) >= 2
    fig.suptitle(f"{experiment['env']}: {experiment['nominal_episodes']} nominal episodes, then {experiment['perturbed_episodes']} "
                 f"under {_perturbation_text(experiment['perturbation'])}\nmean over seeds" + (", band: min to max" if several else ""),
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _num(value: Any, digits: int = 2) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _first_success(summary: dict[str, Any]) -> str:
    first = summary["first_success_after_change"]
    if first is None:
        return f"none in {summary['perturbed_episodes']}"
    return f"{first['perturbed_episode']} (episode {first['episode']})"


def markdown(experiments: list[dict[str, Any]], folder: str, plots: list[str]) -> str:
    """The adaptation report: per experiment its plot and a table of every seed's summary."""
    lines = ["# Adaptation report", "",
             f"Every finished `smc-zoo adapt` run under `{folder}`. Each run trains one agent on the nominal task for N episodes, "
             "then keeps training it (no reset of its learning) for M episodes with the perturbation on every reset. Curves: "
             "return and success of each training episode, mean over seeds, with the min-max band over seeds where 2+ ran; "
             "the dashed line is the change.", ""]
    for experiment, path in zip(experiments, plots):
        curves = experiment["curves"]
        first = next(iter(curves.values()))["runs"][0]["summary"]
        window = first["window"]
        lines += [f"## {experiment['env']}: {_perturbation_text(experiment['perturbation'])} after {experiment['nominal_episodes']} "
                  f"nominal episodes ({experiment['perturbed_episodes']} perturbed)", ""]
        extras = [f"env_kwargs {experiment['env_kwargs']}" if experiment["env_kwargs"] else "",
                  f"reset options in both phases {experiment['reset_options']}" if experiment["reset_options"] else ""]
        if any(extras):
            lines += [f"With {'; '.join(e for e in extras if e)}.", ""]
        lines += [f"![adaptation on {experiment['env']}]({os.path.relpath(path, folder)})", "",
                  f"Return and success rate: means over the last {window} nominal, the first {window} and the last {window} "
                  "perturbed training episodes. First success after the change: the perturbed episode (1 = the first) "
                  "that ended in success."]
        keys = sorted({k for c in curves.values() for r in c["runs"] for k in r["summary"]
                       if k.startswith("rule_") or k == "safety_interventions"})
        shown = [k for k in keys if k in ("rule_adapt", "safety_interventions")]
        names = {"rule_adapt": "adapt-rule firings", "safety_interventions": "safety interventions"}
        if "rule_adapt" in shown:
            lines[-1] += (" Adapt-rule firings (GP-MPC's data manager, per phase): transitions the model was confident about but "
                          "got wrong, so that it removed the interfering old data and kept the new.")
        lines += ["", "| algorithm | seed | episodes nominal / perturbed | return: last nominal | first perturbed | last perturbed | "
                  "success: last nominal | first perturbed | last perturbed | first success after the change | "
                  + "".join(f"{names[k]} nominal / perturbed | " for k in shown).rstrip(),
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|" + "---:|" * len(shown)]
        for label, curve in curves.items():
            for run in curve["runs"]:
                s = run["summary"]
                cells = [label, str(run["seed"]), f"{s['nominal_episodes']} / {s['perturbed_episodes']}",
                         *(_num(s["return"][p]) for p in ("last_nominal", "first_perturbed", "last_perturbed")),
                         *(_num(s["success_rate"][p]) for p in ("last_nominal", "first_perturbed", "last_perturbed")),
                         _first_success(s), *(f"{s[k]['nominal']} / {s[k]['perturbed']}" if k in s else "-" for k in shown)]
                lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def build_report(folder: str) -> dict[str, str]:
    """Rebuild FOLDER/report.md, report.json and plots/*.png from the finished adaptation runs under FOLDER (LOGDIR/adapt)."""
    runs = load_runs(folder)
    if not runs:
        raise ValueError(f"no finished adaptation runs under {folder} (looked for {folder}/ALGO/ENV_seedS/{RUN_FILE})")
    experiments = analyse(runs)
    os.makedirs(os.path.join(folder, "plots"), exist_ok=True)
    slugs: list[str] = []
    for experiment in experiments:
        slug = _slug(experiment, 0)
        slugs.append(slug if slug not in slugs else _slug(experiment, len(slugs)))
    plots = [plot(experiment, os.path.join(folder, "plots", f"{slug}.png")) for experiment, slug in zip(experiments, slugs)]
    report = os.path.join(folder, "report.md")
    with open(report, "w") as handle:
        handle.write(markdown(experiments, folder, plots))
    with open(os.path.join(folder, "report.json"), "w") as handle:
        json.dump({"experiments": experiments, "plots": plots}, handle, indent=1, default=float)
    return {"report": report, "json": os.path.join(folder, "report.json"), "plots": plots}
