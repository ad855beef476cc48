"""Plots and the markdown report, rebuilt from finished runs (`evaluations.npz` + `run.json`).

For each env: learning curves of return and success rate against environment steps and
against training episodes (mean over seeds, 95% seeded bootstrap interval); environment
steps and episodes to reach the success threshold and to reach the best baseline's final
return, with ratios against the best baseline; final performance (IQM with stratified-bootstrap intervals, probability of
improvement over the best baseline); wall-clock time per run. Across envs: IQM of the
final success rate. Where the env counts safety interventions (BallBalance's
`info["safety_interventions"]`), their total over all training episodes of each run, from the
runs' Monitor logs: mean over seeds with a bootstrap interval. Everything also goes to `report.json`. Intervals need 2+ seeds: with one
seed the report gives point values only and says so.
"""

from __future__ import annotations

import csv
import glob
import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from zoo import plural, stats
from zoo.envs import env_name
from zoo.train import RUN_FILE, read_run

DEFAULT_THRESHOLD = 0.8


@dataclass
class Run:
    """One run folder: its run.json and (if finished) its evaluations."""

    dir: str
    record: dict[str, Any]
    evals: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def algo(self) -> str:
        return self.record["algo"]

    @property
    def env(self) -> str:
        return self.record["env"]

    @property
    def seed(self) -> int:
        return int(self.record.get("seed", 0))

    @property
    def finished(self) -> bool:
        return self.record.get("status") == "finished" and "checkpoints" in self.evals

    def safety_interventions(self) -> int | None:
        """Safety interventions summed over the run's finished training episodes (the Monitor logs, `*.monitor.csv`),
        or None if the env does not report them. The env counts them within an episode, so an episode's last
        step holds its total."""
        totals = [training_column_sum(path, "safety_interventions") for path in sorted(glob.glob(os.path.join(glob.escape(self.dir), "*.monitor.csv")))]
        totals = [total for total in totals if total is not None]
        return int(sum(totals)) if totals else None

    def curve(self, key: str) -> np.ndarray:
        """Per-checkpoint mean over evaluation episodes of `results`, `successes` or `task_errors`."""
        values = np.asarray(self.evals[key], dtype=np.float64)
        with stats._quiet():
            return np.nanmean(values, axis=1) if values.ndim == 2 else values


def training_column_sum(monitor_file: str, column: str) -> float | None:
    """The sum of one info column of an SB3 Monitor log (a `#{...}` line, then a csv), or None if it has no such column."""
    with open(monitor_file, newline="") as handle:
        first = handle.readline()
        if not first.startswith("#"):
            handle.seek(0)
        reader = csv.DictReader(handle)
        if column not in (reader.fieldnames or []):
            return None
        return float(sum(float(row[column]) for row in reader if row[column] not in ("", None)))


def load_runs(log_folder: str, algos: list[str] | None = None, envs: list[str] | None = None,
              seeds: list[int] | None = None) -> list[Run]:
    """Every run folder under LOGDIR/*/* with a run.json, optionally filtered."""
    runs = []
    for path in sorted(glob.glob(os.path.join(glob.escape(log_folder), "*", "*", RUN_FILE))):
        record = read_run(os.path.dirname(path))
        if record is None or "algo" not in record or "env" not in record or record.get("kind") == "adapt":
            continue  # adapt runs have their own report (zoo.adapt)
        if (algos and record["algo"] not in algos) or (envs and record["env"] not in envs) or (seeds is not None and record.get("seed") not in seeds):
            continue
        run = Run(os.path.dirname(path), record)
        npz = os.path.join(run.dir, "evaluations.npz")
        if os.path.exists(npz):
            with np.load(npz) as data:
                run.evals = {key: data[key] for key in data.files}
        runs.append(run)
    return runs


def _order(names: list[str], preferred: list[str] | None) -> list[str]:
    preferred = [n for n in (preferred or []) if n in names]
    return preferred + sorted(set(names) - set(preferred))


def first_reach(run: Run, threshold: float) -> tuple[int, int] | None:
    """(env steps, episodes) at the first checkpoint with success rate >= threshold, or None."""
    success = run.curve("successes")
    hits = np.flatnonzero(success >= threshold)
    if hits.size == 0:
        return None
    k = int(hits[0])
    return int(run.evals["checkpoints"][k]), int(run.evals["episodes"][k])


def _to_threshold(runs: list[Run], threshold: float) -> dict[str, Any]:
    """Mean steps/episodes to threshold over seeds; seeds that never reached count at their budget (a lower bound)."""
    steps, episodes, reached = [], [], 0
    for run in runs:
        hit = first_reach(run, threshold)
        if hit is None:
            steps.append(int(run.evals["checkpoints"][-1]))
            episodes.append(int(run.evals["episodes"][-1]))
        else:
            reached += 1
            steps.append(hit[0])
            episodes.append(hit[1])
    return {"steps": float(np.mean(steps)), "episodes": float(np.mean(episodes)), "reached": reached, "seeds": len(runs),
            "censored": reached < len(runs), "per_seed_steps": steps, "per_seed_episodes": episodes}


def _ratio(a: dict[str, Any], b: dict[str, Any], key: str) -> dict[str, Any]:
    """a/b with a bound direction when either side is censored (never reached)."""
    if a["censored"] and b["censored"]:
        return {"value": None, "bound": "none"}
    if b[key] <= 0:
        return {"value": None, "bound": "none"}
    value = a[key] / b[key]
    bound = "exact" if not (a["censored"] or b["censored"]) else ("greater" if a["censored"] else "less")
    return {"value": value, "bound": bound}


def _to_return(curves: dict[str, Any], target: float) -> dict[str, Any]:
    """Steps and episodes at the first checkpoint whose seed-mean return reaches `target` (None if never)."""
    steps, episodes = curves["return_vs_steps"], curves["return_vs_episodes"]
    hits = [i for i, value in enumerate(steps["mean"]) if value >= target - 1e-9]
    if not hits:
        return {"target": target, "steps": None, "episodes": None}
    x_steps = steps["x"][hits[0]]
    hit_episodes = [x for x, value in zip(episodes["x"], episodes["mean"]) if value >= target - 1e-9]
    return {"target": target, "steps": x_steps, "episodes": hit_episodes[0] if hit_episodes else None}


def _common_checkpoints(runs: list[Run]) -> np.ndarray:
    common = set(runs[0].evals["checkpoints"].tolist())
    for run in runs[1:]:
        common &= set(run.evals["checkpoints"].tolist())
    return np.array(sorted(common), dtype=np.int64)


def _aligned(runs: list[Run], key: str, grid: np.ndarray) -> np.ndarray:
    rows = []
    for run in runs:
        index = {int(c): i for i, c in enumerate(run.evals["checkpoints"])}
        rows.append(run.curve(key)[[index[int(c)] for c in grid]])
    return np.array(rows)


def _episode_curves(runs: list[Run], key: str, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Curves against training episodes: the seeds' own episode counts if they agree, else interpolated."""
    episodes = _aligned(runs, "episodes", grid)
    values = _aligned(runs, key, grid)
    if np.all(episodes == episodes[0]):
        return episodes[0], values
    top = episodes[:, -1].min()
    x = np.unique(np.concatenate([e[e <= top] for e in episodes]))
    return x, np.array([np.interp(x, e, v) for e, v in zip(episodes, values)])


def analyse(runs: list[Run], threshold: float = DEFAULT_THRESHOLD, reps: int = 2000, seed: int = 0,
            algo_order: list[str] | None = None, env_order: list[str] | None = None) -> dict[str, Any]:
    """All the numbers of the report (JSON-friendly)."""
    finished = [run for run in runs if run.finished]
    result: dict[str, Any] = {"threshold": threshold, "bootstrap_reps": reps, "bootstrap_seed": seed, "confidence": 0.95,
                              "envs": {}, "runs": [], "failed": []}
    for run in runs:
        entry = {"algo": run.algo, "env": run.env, "seed": run.seed, "status": run.record.get("status"), "dir": run.dir,
                 "timesteps": run.record.get("timesteps"), "episodes": run.record.get("episodes"),
                 "wall_time_s": run.record.get("wall_time_s"), "train_time_s": run.record.get("train_time_s"),
                 "eval_time_s": run.record.get("eval_time_s")}
        result["runs"].append(entry)
        if not run.finished:
            unevaluated = run.record.get("status") == "finished" and run.record.get("eval_freq") == -1
            result["failed"].append({**entry, "error": run.record.get("error")
                                     or ("trained without evaluation (--eval-freq -1)" if unevaluated else "no evaluations.npz")})
    env_ids = _order(sorted({run.env for run in finished}), env_order)
    result["env_order"] = env_ids
    for env_id in env_ids:
        env_runs = [run for run in finished if run.env == env_id]
        algos = _order(sorted({run.algo for run in env_runs}), algo_order)
        per_algo: dict[str, Any] = {}
        for algo in algos:
            group = sorted([run for run in env_runs if run.algo == algo], key=lambda r: r.seed)
            grid = _common_checkpoints(group)
            returns, successes = _aligned(group, "results", grid), _aligned(group, "successes", grid)
            curves = {}
            for name, values in (("return", returns), ("success", successes)):
                center, lo, hi = stats.bootstrap_mean_ci(values, reps, seed)
                curves[f"{name}_vs_steps"] = {"x": grid.tolist(), "mean": center.tolist(), "low": lo.tolist(), "high": hi.tolist(),
                                              "per_seed": values.tolist()}
                x, per_seed = _episode_curves(group, "results" if name == "return" else "successes", grid)
                center, lo, hi = stats.bootstrap_mean_ci(per_seed, reps, seed)
                curves[f"{name}_vs_episodes"] = {"x": np.asarray(x).tolist(), "mean": center.tolist(), "low": lo.tolist(),
                                                 "high": hi.tolist()}
            final_return = returns[:, -1]
            final_success = successes[:, -1]
            final_error = np.array([run.curve("task_errors")[-1] for run in group])
            per_algo[algo] = {
                "seeds": [run.seed for run in group],
                "baseline": bool(group[0].record.get("baseline", False)),
                "budget": int(grid[-1]),
                "curves": curves,
                "to_threshold": _to_threshold(group, threshold),
                "final": {
                    "return_per_seed": final_return.tolist(),
                    "return_mean": float(final_return.mean()),
                    "return_iqm": stats.stratified_bootstrap_ci(final_return, stats.iqm, reps, seed),
                    "success_per_seed": final_success.tolist(),
                    "success_mean": float(np.nanmean(final_success)) if np.isfinite(final_success).any() else None,
                    "success_iqm": stats.stratified_bootstrap_ci(final_success, stats.iqm, reps, seed) if np.isfinite(final_success).all() else None,
                    "task_error_mean": float(np.nanmean(final_error)) if np.isfinite(final_error).any() else None,
                },
                "wall_time_s": [run.record.get("wall_time_s") for run in group],
                "safety_interventions": _safety(group, reps, seed),
            }
        baselines = [a for a in algos if per_algo[a]["baseline"]]
        best = None
        if baselines:
            best = min(baselines, key=lambda a: (per_algo[a]["to_threshold"]["seeds"] - per_algo[a]["to_threshold"]["reached"],
                                                 per_algo[a]["to_threshold"]["steps"], -per_algo[a]["final"]["return_mean"]))
        for algo in algos:
            info = per_algo[algo]
            if best is None:
                info["vs_best_baseline"] = None
                continue
            ref = per_algo[best]
            info["vs_best_baseline"] = {
                "baseline": best,
                "steps_ratio": _ratio(info["to_threshold"], ref["to_threshold"], "steps"),
                "episodes_ratio": _ratio(info["to_threshold"], ref["to_threshold"], "episodes"),
                "poi_return": stats.poi_ci(np.array(info["final"]["return_per_seed"]), np.array(ref["final"]["return_per_seed"]), reps, seed),
            }
        if best is not None:  # data to match the best baseline's final return (on the seed-mean curve)
            target = per_algo[best]["final"]["return_mean"]
            start = per_algo[best]["curves"]["return_vs_steps"]["mean"][0]
            if target <= start:  # the baseline ended no better than it started: every algorithm would "reach" it at once
                for algo in algos:
                    per_algo[algo]["to_baseline_return"] = {"target": target, "start": start, "not_improved": True, "steps": None,
                                                            "episodes": None, "steps_ratio": None, "episodes_ratio": None}
            else:
                for algo in algos:
                    per_algo[algo]["to_baseline_return"] = _to_return(per_algo[algo]["curves"], target)
                ref = per_algo[best]["to_baseline_return"]
                for algo in algos:
                    info = per_algo[algo]["to_baseline_return"]
                    info["steps_ratio"] = info["steps"] / ref["steps"] if info["steps"] is not None and ref["steps"] else None
                    info["episodes_ratio"] = info["episodes"] / ref["episodes"] if info["episodes"] is not None and ref["episodes"] else None
        budgets = sorted({per_algo[a]["budget"] for a in algos})
        result["envs"][env_id] = {"algos": algos, "best_baseline": best, "per_algo": per_algo,
                                  "budgets_differ": len(budgets) > 1,
                                  "reports_safety": any(per_algo[a]["safety_interventions"] is not None for a in algos)}
    result["aggregate"] = _aggregate(result, reps, seed)
    return result


def _safety(group: list[Run], reps: int, seed: int) -> dict[str, Any] | None:
    """Safety interventions over all training episodes of each seed, their mean over seeds with a bootstrap interval
    (None when no run of the group has them; seeds without them are left out and counted in `missing`)."""
    per_run = {run.dir: run.safety_interventions() for run in group}
    counted = [value for value in per_run.values() if value is not None]
    if not counted:
        return None
    center, lo, hi = stats.bootstrap_mean_ci(np.array(counted, dtype=np.float64), reps, seed)
    return {"per_seed": [per_run[run.dir] for run in group], "per_run": per_run, "mean": (float(center[0]), float(lo[0]), float(hi[0])),
            "seeds": len(counted), "missing": [run.seed for run in group if per_run[run.dir] is None]}


def _aggregate(result: dict[str, Any], reps: int, seed: int) -> dict[str, Any]:
    """IQM of final success rate over every (seed, env) of each algorithm present on every env."""
    envs = result["env_order"]
    if not envs:
        return {}
    algos = [a for a in result["envs"][envs[0]]["algos"] if all(a in result["envs"][e]["per_algo"] for e in envs)]
    out = {}
    for algo in algos:
        columns = [result["envs"][e]["per_algo"][algo]["final"]["success_per_seed"] for e in envs]
        n = min(len(c) for c in columns)
        matrix = np.array([c[:n] for c in columns], dtype=np.float64).T  # (runs, envs)
        if not np.isfinite(matrix).all():
            continue
        out[algo] = {"success_iqm": stats.stratified_bootstrap_ci(matrix, stats.iqm, reps, seed), "runs_per_env": n, "envs": envs}
    return out


# ---- plots ----------------------------------------------------------------------------


def _colors(algos: list[str]) -> dict[str, Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {algo: cmap(i % 10) for i, algo in enumerate(algos)}


def _dot(ax: Any, row: int, triple: Any, n_seeds: int, color: Any) -> None:
    """A point estimate with its interval as a whisker (no bar from 0: with negative returns a bar
    would make the worse algorithm the longer one); no whisker for one seed."""
    point, lo, hi = triple
    xerr = [[point - lo], [hi - point]] if n_seeds >= 2 else None
    ax.errorbar([point], [row], xerr=xerr, fmt="o", color=color, capsize=4, markersize=7)


def plot(result: dict[str, Any], out_dir: str) -> dict[str, str]:
    """Write the PNGs into `out_dir`; returns {env id or "final_iqm": the PNG's path}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    written = {}
    all_algos = []
    for env_id in result["env_order"]:
        all_algos += [a for a in result["envs"][env_id]["algos"] if a not in all_algos]
    colors = _colors(all_algos)
    for env_id in result["env_order"]:
        env = result["envs"][env_id]
        fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharey="row")
        panels = [("return_vs_steps", "environment steps", "evaluation return"),
                  ("return_vs_episodes", "training episodes (trials)", "evaluation return"),
                  ("success_vs_steps", "environment steps", "success rate"),
                  ("success_vs_episodes", "training episodes (trials)", "success rate")]
        for ax, (key, xlabel, ylabel) in zip(axes.flat, panels):
            for algo in env["algos"]:
                curve = env["per_algo"][algo]["curves"][key]
                n = len(env["per_algo"][algo]["seeds"])
                ax.plot(curve["x"], curve["mean"], color=colors[algo], label=f"{algo} ({plural(n, 'seed')})", marker="o", markersize=3)
                if n >= 2:
                    ax.fill_between(curve["x"], curve["low"], curve["high"], color=colors[algo], alpha=0.2, linewidth=0)
            if key.startswith("success"):
                ax.axhline(result["threshold"], color="grey", linestyle="--", linewidth=1)
                ax.set_ylim(-0.05, 1.05)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(loc="best", fontsize=8)
        several = min(len(env["per_algo"][a]["seeds"]) for a in env["algos"]) >= 2
        fig.suptitle(f"{env_id}: mean over seeds, " + ("95% bootstrap interval" if several else "no interval where 1 seed ran (2+ needed)"))
        fig.tight_layout()
        path = os.path.join(out_dir, f"{env_name(env_id)}_curves.png")
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written[env_id] = path

    if result["env_order"]:
        n_panels = len(result["env_order"]) + (1 if result["aggregate"] else 0)
        fig, axes = plt.subplots(1, n_panels, figsize=(4.2 * n_panels, 0.6 * len(all_algos) + 1.8), squeeze=False)
        for ax, env_id in zip(axes[0], result["env_order"]):
            env = result["envs"][env_id]
            for i, algo in enumerate(env["algos"]):
                _dot(ax, i, env["per_algo"][algo]["final"]["return_iqm"], len(env["per_algo"][algo]["seeds"]), colors[algo])
            ax.set_yticks(range(len(env["algos"])), env["algos"])
            ax.set_ylim(-0.6, len(env["algos"]) - 0.4)
            ax.set_title(f"{env_id}\nfinal return IQM (right is better)", fontsize=9)
            ax.grid(axis="x", alpha=0.3)
        if result["aggregate"]:
            ax = axes[0][-1]
            algos = list(result["aggregate"])
            for i, algo in enumerate(algos):
                _dot(ax, i, result["aggregate"][algo]["success_iqm"], result["aggregate"][algo]["runs_per_env"], colors[algo])
            ax.set_yticks(range(len(algos)), algos)
            ax.set_ylim(-0.6, len(algos) - 0.4)
            ax.set_xlim(0, 1)
            ax.set_title("all envs\nfinal success rate IQM", fontsize=9)
            ax.grid(axis="x", alpha=0.3)
        fig.tight_layout()
        path = os.path.join(out_dir, "final_iqm.png")
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written["final_iqm"] = path
    return written


# ---- markdown -------------------------------------------------------------------------


def _num(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def _count(x: float) -> str:
    return f"{x:.0f}" if float(x).is_integer() else f"{x:.1f}"


def _interval(triple: Any, digits: int = 2, n_seeds: int = 2) -> str:
    """'point [low, high]'; the point alone with fewer than 2 seeds (an interval needs 2+)."""
    if triple is None:
        return "-"
    point, lo, hi = triple
    if n_seeds < 2:
        return _num(point, digits)
    return f"{_num(point, digits)} [{_num(lo, digits)}, {_num(hi, digits)}]"


def _safety_cell(safety: dict[str, Any] | None) -> str:
    """'mean [low, high]' of a run group's safety interventions ('-' if not reported; no interval under 2 seeds)."""
    if safety is None:
        return "-"
    text = _interval(safety["mean"], digits=1, n_seeds=safety["seeds"])
    return text + (f" ({len(safety['missing'])} seeds without counts)" if safety["missing"] else "")


def _ratio_text(ratio: dict[str, Any]) -> str:
    if ratio["value"] is None:
        return "-"
    prefix = {"exact": "", "greater": "> ", "less": "< "}[ratio["bound"]]
    return f"{prefix}{ratio['value']:.2f}"


def _threshold_cell(info: dict[str, Any], key: str) -> str:
    value = info[key]
    text = f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"
    return f"> {text}" if info["reached"] == 0 else (f">= {text}" if info["censored"] else text)


def markdown(result: dict[str, Any], log_folder: str, plots: dict[str, str], title: str = "Zoo report", notes: list[str] | None = None) -> str:
    """The report as markdown; links relative to LOGDIR."""
    rel = lambda path: os.path.relpath(path, log_folder)  # noqa: E731
    n_runs, n_failed = len(result["runs"]), len(result["failed"])
    algos = sorted({r["algo"] for r in result["runs"]})
    seeds = sorted({r["seed"] for r in result["runs"]})
    lines = [f"# {title}", "",
             f"{plural(n_runs, 'run')} in `{log_folder}`: {n_runs - n_failed} finished, {n_failed} failed. "
             f"Algorithms: {', '.join(algos)}. Envs: {', '.join(sorted({r['env'] for r in result['runs']}))}. Seeds: {', '.join(map(str, seeds))}.",
             "",
             f"Curves: mean over seeds of the mean over evaluation episodes, with a 95% percentile bootstrap interval over seeds "
             f"({result['bootstrap_reps']} resamples, seed {result['bootstrap_seed']}). Success threshold: success rate >= "
             f"{result['threshold']:g} at an evaluation checkpoint. IQM and probability of improvement as rliable defines them, "
             f"with stratified-bootstrap intervals (`zoo/stats.py`).", ""]
    one_seed = sorted({f"{algo} on {env_id}" for env_id in result["env_order"] for algo, info in result["envs"][env_id]["per_algo"].items()
                       if len(info["seeds"]) < 2})
    if one_seed:
        notes = [*(notes or []), f"Intervals need 2+ seeds; they are omitted where only 1 seed ran ({', '.join(one_seed)}): "
                 "the numbers there are single runs."]
    for note in notes or []:
        lines += [f"> {note}", ""]
    for env_id in result["env_order"]:
        env = result["envs"][env_id]
        best = env["best_baseline"]
        lines += [f"## {env_id}", "", f"![learning curves of {env_id}]({rel(plots[env_id])})" if env_id in plots else "", ""]
        if env["budgets_differ"]:
            lines += ["> The algorithms ran with different budgets on this env: final numbers are not comparable.", ""]
        lines += [f"### Data to reach {result['threshold']:g} success rate", "",
                  "Mean over seeds of the environment steps and training episodes at the first checkpoint whose success rate "
                  "reaches the threshold; a seed that never reached it counts at its budget, making the mean a lower bound "
                  "(`>=`, or `>` if no seed reached it). Ratios are against the best baseline"
                  + (f" (**{best}**: fewest steps to threshold)" if best else " (none ran)") + "; < 1 means less data.", "",
                  "| algorithm | env steps | episodes | seeds reaching | steps / best baseline | episodes / best baseline |",
                  "|---|---:|---:|---:|---:|---:|"]
        for algo in env["algos"]:
            info = env["per_algo"][algo]
            t = info["to_threshold"]
            vs = info["vs_best_baseline"]
            lines.append(f"| {algo} | {_threshold_cell(t, 'steps')} | {_threshold_cell(t, 'episodes')} | {t['reached']}/{t['seeds']} | "
                         f"{_ratio_text(vs['steps_ratio']) if vs else '-'} | {_ratio_text(vs['episodes_ratio']) if vs else '-'} |")
        if best is not None and env["per_algo"][best]["to_baseline_return"].get("not_improved"):
            info = env["per_algo"][best]["to_baseline_return"]
            lines += ["", "### Data to reach the best baseline's final return", "",
                      f"Not computed: **{best}** ended with a mean return of {info['target']:.2f}, no better than its "
                      f"{info['start']:.2f} at step 0, so every algorithm would \"reach\" it at once."]
        elif best is not None:
            target = env["per_algo"][best]["to_baseline_return"]["target"]
            lines += ["", f"### Data to reach the best baseline's final return ({target:.2f})", "",
                      f"The first checkpoint at which the mean return over seeds reaches the final mean return of **{best}**; "
                      "ratios against the steps (episodes) it took that baseline.", "",
                      "| algorithm | env steps | episodes | steps / best baseline | episodes / best baseline |", "|---|---:|---:|---:|---:|"]
            for algo in env["algos"]:
                info = env["per_algo"][algo]["to_baseline_return"]
                never = f"> {env['per_algo'][algo]['budget']}"
                lines.append(f"| {algo} | {info['steps'] if info['steps'] is not None else never} | "
                             f"{_count(info['episodes']) if info['episodes'] is not None else '-'} | "
                             f"{_num(info['steps_ratio'])} | {_num(info['episodes_ratio'])} |")
        safety = env.get("reports_safety", False)
        lines += ["", "### Final performance", "",
                  "At the last checkpoint (budget in env steps). Return: mean and IQM [95% CI] over seeds; success rate: IQM [95% CI]; "
                  "P(> best baseline): probability that a run of the algorithm ends with a higher return than a run of the best baseline."
                  + (" Safety interventions: the env's safety layer stepping in, summed over all finished training episodes of a run; "
                     "mean over seeds [95% bootstrap CI]." if safety else ""), "",
                  "| algorithm | budget | return mean | return IQM [95% CI] | success IQM [95% CI] | final task error | P(> best baseline) |"
                  + (" safety interventions in training |" if safety else ""),
                  "|---|---:|---:|---:|---:|---:|---:|" + ("---:|" if safety else "")]
        for algo in env["algos"]:
            info = env["per_algo"][algo]
            final, vs = info["final"], info["vs_best_baseline"]
            n = len(info["seeds"])
            poi_seeds = min(n, len(env["per_algo"][best]["seeds"])) if best else 0
            poi = _interval(vs["poi_return"], n_seeds=poi_seeds) if vs and algo != best else "-"
            lines.append(f"| {algo} | {info['budget']} | {_num(final['return_mean'])} | {_interval(final['return_iqm'], n_seeds=n)} | "
                         f"{_interval(final['success_iqm'], n_seeds=n)} | {_num(final['task_error_mean'], 3)} | {poi} |"
                         + (f" {_safety_cell(info['safety_interventions'])} |" if safety else ""))
        lines += ["", "<details><summary>Learning-curve numbers (mean [95% CI] at each checkpoint)</summary>", ""]
        for key, label in (("return_vs_steps", "return"), ("success_vs_steps", "success rate")):
            lines += [f"{label} against environment steps:", "", "| env steps | " + " | ".join(env["algos"]) + " |",
                      "|---:|" + "---:|" * len(env["algos"])]
            grid = sorted({x for algo in env["algos"] for x in env["per_algo"][algo]["curves"][key]["x"]})
            for x in grid:
                cells = []
                for algo in env["algos"]:
                    curve = env["per_algo"][algo]["curves"][key]
                    if x in curve["x"]:
                        i = curve["x"].index(x)
                        cells.append(_interval((curve["mean"][i], curve["low"][i], curve["high"][i]),
                                               n_seeds=len(env["per_algo"][algo]["seeds"])))
                    else:
                        cells.append("")
                lines.append(f"| {x} | " + " | ".join(cells) + " |")
            lines.append("")
        lines += ["</details>", ""]
        lines += ["### Runs", "", "| algorithm | seed | status | env steps | episodes | wall time (s) | training (s) | evaluation (s) | "
                  + ("safety interventions | " if safety else "") + "folder |",
                  "|---|---:|---|---:|---:|---:|---:|---:|" + ("---:|" if safety else "") + "---|"]
        for run in sorted([r for r in result["runs"] if r["env"] == env_id], key=lambda r: (r["algo"], r["seed"])):
            count = (env["per_algo"].get(run["algo"], {}).get("safety_interventions") or {}).get("per_run", {}).get(run["dir"])
            lines.append(f"| {run['algo']} | {run['seed']} | {run['status']} | {run['timesteps'] or '-'} | {run['episodes'] if run['episodes'] is not None else '-'} | "
                         f"{_num(run['wall_time_s'], 1)} | {_num(run['train_time_s'], 1)} | {_num(run['eval_time_s'], 1)} | "
                         + (f"{count if count is not None else '-'} | " if safety else "") + f"[{rel(run['dir'])}]({rel(run['dir'])}) |")
        lines.append("")
    if result["aggregate"]:
        lines += ["## All envs", ""]
        if "final_iqm" in plots:
            lines += [f"![final IQM]({rel(plots['final_iqm'])})", ""]
        lines += ["IQM of the final success rate over every (seed, env) run, stratified bootstrap over seeds within each env.", "",
                  "| algorithm | runs per env | success IQM [95% CI] |", "|---|---:|---:|"]
        for algo, info in result["aggregate"].items():
            lines.append(f"| {algo} | {info['runs_per_env']} | {_interval(info['success_iqm'], n_seeds=info['runs_per_env'])} |")
        lines.append("")
    if result["failed"]:
        lines += ["## Failed runs", "", "Rerun the same `smc-zoo compare` command to redo them (finished runs are kept).", "",
                  "| algorithm | env | seed | error | log |", "|---|---|---:|---|---|"]
        for run in result["failed"]:
            error = str(run["error"]).replace("|", "\\|").replace("\n", " ")[:300]
            log = os.path.join(run["dir"], "error.txt")
            link = f"[error.txt]({rel(log)})" if os.path.exists(log) else "-"
            lines.append(f"| {run['algo']} | {run['env']} | {run['seed']} | {error} | {link} |")
        lines.append("")
    return "\n".join(lines)


def build(log_folder: str, algos: list[str] | None = None, envs: list[str] | None = None, seeds: list[int] | None = None,
          threshold: float = DEFAULT_THRESHOLD, reps: int = 2000, seed: int = 0, write_report: bool = True,
          notes: list[str] | None = None) -> dict[str, str]:
    """Rebuild plots (and report.md / report.json) from the runs under `log_folder`."""
    if not 0 < threshold <= 1:
        raise ValueError(f"the success threshold is a success rate in (0, 1], got {threshold}")
    runs = load_runs(log_folder, algos, envs, seeds)
    if not runs:
        raise ValueError(f"no runs under {log_folder} (looked for {log_folder}/ALGO/ENV_*/{RUN_FILE})")
    result = analyse(runs, threshold, reps, seed, algo_order=algos, env_order=envs)
    plots = plot(result, os.path.join(log_folder, "plots"))
    written = {"plots": os.path.join(log_folder, "plots")}
    if write_report:
        report_path = os.path.join(log_folder, "report.md")
        with open(report_path, "w") as handle:
            handle.write(markdown(result, log_folder, plots, notes=notes))
        with open(os.path.join(log_folder, "report.json"), "w") as handle:
            json.dump(result, handle, indent=1, default=float)
        written.update(report=report_path, json=os.path.join(log_folder, "report.json"))
    return written
