"""`smc-zoo` (also `python -m zoo`): list, train, evaluate, compare, adapt, plot, report, tune, bench.

    smc-zoo list
    smc-zoo train --algo sac --env SMC/ArmDynamics-v0 -n 20000 --seed 0 -f logs
    smc-zoo evaluate --algo sac --env SMC/ArmDynamics-v0 -f logs --episodes 10 [--video 2]
    smc-zoo compare --algos gp_mpc sac her --envs SMC/ArmDynamics-v0 --seeds 2 -n 2000 -f logs/compare
    smc-zoo adapt --algo gp_mpc --env SMC/ArmDynamics-v0 --perturbation payload_mass:0.5 --nominal-episodes 10 --perturbed-episodes 10
    smc-zoo report -f logs/compare
    smc-zoo tune --algo sac --env SMC/ArmDynamics-v0 --n-trials 20 -n 5000
    smc-zoo bench envs [--write-docs] [--check]

See docs/zoo.md.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import shlex
import sys
from typing import Any

from zoo import EVAL_SEED_OFFSET, plural

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCHMARKS = {"envs": "bench_envs.py", "gp": "bench_gp.py"}


class UsageError(Exception):
    """A bad argument: printed with the usage, exit status 2."""


def _positive_int(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0 or value != float(text):
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _eval_freq(text: str) -> int:
    """--eval-freq: a positive number of steps, or -1 (no evaluation, as rl-baselines3-zoo)."""
    if text.strip() == "-1":
        return -1
    try:
        return _positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a positive number of steps, or -1 for no evaluation, got {text!r}") from None


def _add_env_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env-kwargs", nargs="+", default=None, metavar="KEY:VALUE",
                        help="env constructor arguments (YAML values), e.g. distractor_dims:2")
    parser.add_argument("--reset-options", nargs="+", default=None, metavar="KEY:VALUE",
                        help="options passed to every env reset, e.g. a perturbation for the whole run: payload_mass:0.5 "
                             "(smc_envs.PersistentResetOptions; hyperparameter key reset_options)")


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-n", "--n-timesteps", type=_positive_int, default=None,
                        help="budget in environment steps (default: n_timesteps of the hyperparameter file)")
    parser.add_argument("-f", "--log-folder", default="logs", help="log folder (default: logs)")
    _add_env_options(parser)
    parser.add_argument("-params", "--hyperparams", nargs="+", default=None, metavar="KEY:VALUE",
                        help="override hyperparameters (YAML values), e.g. learning_rate:0.001 or "
                             "env_wrapper:smc_envs.PersistentResetOptions")
    parser.add_argument("--eval-freq", type=_eval_freq, default=None,
                        help="evaluate every N environment steps (default: budget / 10; -1: no evaluation, train only)")
    parser.add_argument("--eval-episodes", type=_positive_int, default=5, help="episodes per evaluation (default: 5)")
    parser.add_argument("--eval-seed-offset", type=int, default=EVAL_SEED_OFFSET,
                        help=f"evaluation episodes use seed + this (default {EVAL_SEED_OFFSET}, the seeds used in development; "
                             "pick another for a headline on fresh evaluation seeds)")
    parser.add_argument("--stop-at-success", type=float, default=None, metavar="RATE",
                        help="stop a run at the first checkpoint whose success rate is at least RATE, in (0, 1] "
                             "(steps to that threshold need nothing after it)")
    parser.add_argument("--gym-packages", nargs="+", default=[], help="modules to import first (they register more envs)")
    parser.add_argument("--num-threads", type=int, default=1, help="torch threads per run (default: 1; 0 leaves torch's default)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="smc-zoo", description="Train, evaluate and compare agents against SB3 baselines.",
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog="See docs/zoo.md.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("list", help="registered envs and algorithms")
    p.add_argument("--all", action="store_true", help="every registered Gymnasium id, not only SMC/")
    p.add_argument("--gym-packages", nargs="+", default=[])

    p = sub.add_parser("train", help="train one agent (rl-baselines3-zoo layout)")
    p.add_argument("--algo", required=True)
    p.add_argument("--env", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-P", "--progress", action="store_true", help="progress bar over environment steps")
    p.add_argument("--verbose", type=int, default=0)
    _add_run_options(p)

    p = sub.add_parser("evaluate", aliases=["enjoy"], help="evaluate a trained agent (only load runs you trust)",
                       description=EVALUATE_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", required=True)
    p.add_argument("--env", required=True)
    p.add_argument("-f", "--folder", "--log-folder", dest="log_folder", default="logs")
    p.add_argument("--exp-id", default="0", help="run id N of ENV_N (or a suffix such as seed0); 0: the latest finished run")
    length = p.add_mutually_exclusive_group()
    length.add_argument("--episodes", "--n-episodes", dest="episodes", type=_positive_int, default=None,
                        help="number of evaluation episodes (default 10)")
    length.add_argument("-n", "--n-timesteps", type=_positive_int, default=None,
                        help="environment steps, as rl-baselines3-zoo's enjoy -n: evaluates the whole episodes they make "
                             "(ceil(N / episode length))")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--load-best", action="store_true", help="best_model instead of the final model")
    p.add_argument("--stochastic", action="store_true", help="sample actions instead of the deterministic ones")
    p.add_argument("--reset-options", nargs="+", default=None, metavar="KEY:VALUE",
                   help="reset options over the run's own, e.g. evaluate under a perturbation: payload_mass:0.5")
    p.add_argument("--video", type=int, default=0, metavar="N",
                   help="also record N episodes into RUN/videos/ (MP4 with imageio[ffmpeg], else GIF)")
    p.add_argument("--env-kwargs", nargs="+", default=None, metavar="KEY:VALUE",
                   help="env arguments over the run's own, e.g. evaluate PourBandit on the held-out mugs: mugs:test")
    p.add_argument("--gym-packages", nargs="+", default=[])

    p = sub.add_parser("compare", help="every algorithm on every env for every seed, then the report")
    p.add_argument("--algos", nargs="+", required=True)
    p.add_argument("--envs", nargs="+", required=True)
    p.add_argument("--seeds", type=_positive_int, default=3, help="number of seeds (0 .. N-1, from --seed-offset); default 3")
    p.add_argument("--seed-offset", type=int, default=0)
    p.add_argument("--n-jobs", type=_positive_int, default=1, help="runs at once (processes, or Ray tasks in flight)")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--ray-address", default=None, help="Ray cluster address (e.g. auto, or HEAD_IP:6379); default: a local Ray")
    p.add_argument("--overwrite", action="store_true", help="redo runs finished with other settings")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    _add_report_options(p)
    _add_run_options(p)

    p = sub.add_parser("adapt", help="the adaptation experiment: train nominal for N episodes, then on under a perturbation for M",
                       description=ADAPT_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", required=True)
    p.add_argument("--env", required=True)
    p.add_argument("--perturbation", nargs="+", required=True, metavar="KEY:VALUE",
                   help="reset options added to every episode after the change, e.g. payload_mass:0.5 (the env's perturbations: see its page)")
    p.add_argument("--nominal-episodes", type=_positive_int, required=True, metavar="N", help="training episodes before the change")
    p.add_argument("--perturbed-episodes", type=_positive_int, required=True, metavar="M", help="training episodes after it")
    p.add_argument("--seeds", type=_positive_int, default=3, help="number of seeds (from --seed-offset); default 3")
    p.add_argument("--seed-offset", type=int, default=0)
    p.add_argument("-f", "--log-folder", default="logs", help="runs go to LOGDIR/adapt/ALGO/ENV_seedS, the report to LOGDIR/adapt")
    _add_env_options(p)
    p.add_argument("-params", "--hyperparams", nargs="+", default=None, metavar="KEY:VALUE", help="override hyperparameters (YAML values)")
    p.add_argument("--overwrite", action="store_true", help="redo runs finished with other settings")
    p.add_argument("-P", "--progress", action="store_true", help="progress bar over training episodes")
    p.add_argument("--verbose", type=int, default=0)
    p.add_argument("--gym-packages", nargs="+", default=[])
    p.add_argument("--num-threads", type=int, default=1, help="torch threads (default: 1; 0 leaves torch's default)")

    for name, text in (("report", "rebuild plots and report.md from finished runs"), ("plot", "rebuild the plots only")):
        p = sub.add_parser(name, help=text)
        p.add_argument("-f", "--log-folder", default="logs")
        p.add_argument("--algos", nargs="+", default=None)
        p.add_argument("--envs", nargs="+", default=None)
        _add_report_options(p)

    p = sub.add_parser("tune", help="hyperparameter search with Optuna (resumable; writes best.yml)")
    p.add_argument("--algo", required=True)
    p.add_argument("--env", required=True)
    p.add_argument("--n-trials", type=_positive_int, default=20, help="trials in the study, resumed ones included (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of every trial's run and of the sampler")
    p.add_argument("--sampler", choices=("tpe", "random"), default="tpe")
    p.add_argument("--pruner", choices=("median", "none"), default="median")
    p.add_argument("--n-startup-trials", type=int, default=5, help="random trials before TPE, and unpruned trials (default 5)")
    p.add_argument("-n", "--n-timesteps", type=_positive_int, default=None, help="budget of each trial (default: the file's n_timesteps)")
    p.add_argument("-f", "--log-folder", default="logs", help="the study goes to LOGDIR/tune/ALGO/ENV (default: logs)")
    p.add_argument("--env-kwargs", nargs="+", default=None, metavar="KEY:VALUE")
    p.add_argument("--eval-freq", type=_positive_int, default=None, help="evaluate every N steps (default: budget / 10)")
    p.add_argument("--eval-episodes", type=_positive_int, default=5)
    p.add_argument("--reset-options", nargs="+", default=None, metavar="KEY:VALUE", help="options passed to every env reset")
    p.add_argument("--gym-packages", nargs="+", default=[])
    p.add_argument("--num-threads", type=int, default=1)

    p = sub.add_parser("bench", help="benchmarks: envs (throughput, memory) or gp (GP latency)",
                       description="Run a benchmark script of benchmarks/. By default its output goes to LOGDIR/bench/WHICH.txt and "
                                   "docs/benchmarks.md is left alone (--write-docs updates it). Exit status 0 when the benchmark ran, "
                                   "whether or not it met its targets (it prints them); with --check, 1 when a target was missed.")
    p.add_argument("which", choices=sorted(BENCHMARKS))
    _add_bench_options(p)
    p.add_argument("args", nargs=argparse.REMAINDER, help="passed to the benchmark script (the options above may come among them)")
    return parser


def _add_bench_options(parser: argparse.ArgumentParser, defaults: bool = True) -> None:
    keep = {} if defaults else {"default": argparse.SUPPRESS}
    parser.add_argument("-f", "--log-folder", **({"default": "logs"} if defaults else keep),
                        help="the output goes to LOGDIR/bench/WHICH.txt (default: logs)")
    parser.add_argument("--write-docs", action="store_true", **keep, help="update the checkout's docs/benchmarks.md")
    parser.add_argument("--check", action="store_true", **keep, help="exit 1 when a target is missed")


EVALUATE_DESCRIPTION = """Evaluate a trained agent of LOGDIR/ALGO/ENV_N on seeded episodes.

Only load runs you trust: the model files (SB3 .zip archives hold pickles) and
ENV/vecnormalize.pkl are unpickled, and unpickling runs code, so a run folder from
someone else can run anything on this machine."""


ADAPT_DESCRIPTION = """Train an agent on the nominal task for --nominal-episodes training episodes, then keep training
the same agent (one learn call: no reset of its model, data, optimiser or schedules) for
--perturbed-episodes more, with --perturbation in the reset options of every episode after the
change. Records every training episode (return, success, task error, whether perturbed) in
LOGDIR/adapt/ALGO/ENV_seedS/episodes.csv and rebuilds LOGDIR/adapt/report.md with its plots."""


def _add_report_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--success-threshold", type=float, default=0.8, help="success rate for the data-to-threshold table (default 0.8)")
    parser.add_argument("--bootstrap-reps", type=_positive_int, default=2000)
    parser.add_argument("--bootstrap-seed", type=int, default=0)


def _own_entries(algo: str) -> dict[str, str]:
    """{env id: "hyperparameters" or "budget only"} for the entries of an algorithm's file (default excluded):
    an entry that sets nothing but n_timesteps on top of `default` is a budget, not tuned values."""
    from zoo import registry
    from zoo.hyperparams import load_file

    data = load_file(registry.get(algo).hyperparams_path())
    default = {k: v for k, v in data.get("default", {}).items() if k != "n_timesteps"}
    return {env_id: "hyperparameters" if {k: v for k, v in entry.items() if k != "n_timesteps"} != default else "budget only"
            for env_id, entry in data.items() if env_id != "default"}


def cmd_list(args: argparse.Namespace) -> int:
    import gymnasium as gym

    import smc_envs
    from zoo import registry
    from zoo.envs import import_packages

    import_packages(args.gym_packages)
    ids = sorted(gym.registry) if args.all else smc_envs.registered_ids()
    rows = registry.table()
    entries = {row["name"]: _own_entries(row["name"]) if row["target"] != "?" else {} for row in rows}
    print("Environments" + ("" if args.all else " (SMC/; --all for every Gymnasium id)")
          + ", with the algorithms whose hyperparameter file has an entry of its own for them:")
    width = max(len(i) for i in ids)
    for env_id in ids:
        own = [name for name, kinds in entries.items() if kinds.get(env_id) == "hyperparameters"]
        budget = [name for name, kinds in entries.items() if kinds.get(env_id) == "budget only"]
        print(f"  {env_id:{width}s}  hyperparameters: {', '.join(own) if own else '-'}"
              + (f"  (budget only: {', '.join(budget)})" if budget else ""))
    print("\nAlgorithms:")
    width = max(len(row["name"]) for row in rows)
    for row in rows:
        print(f"  {row['name']:{width}s}  {row['kind']:8s}  {row['target']:32s}  {row['status']}")
        if row["description"]:
            print(f"  {'':{width}s}  {row['description']}")
    return 0


def _run_spec(args: argparse.Namespace) -> Any:
    from zoo.hyperparams import parse_kv
    from zoo.train import RunSpec

    return RunSpec(algo=args.algo, env=args.env, seed=args.seed, n_timesteps=args.n_timesteps, eval_freq=args.eval_freq,
                   eval_episodes=args.eval_episodes, hyperparams=parse_kv(args.hyperparams, "--hyperparams"),
                   env_kwargs=parse_kv(args.env_kwargs, "--env-kwargs"), eval_seed_offset=args.eval_seed_offset,
                   reset_options=parse_kv(args.reset_options, "--reset-options"), stop_at_success=args.stop_at_success)


def cmd_train(args: argparse.Namespace) -> int:
    from zoo.envs import import_packages
    from zoo.train import resolve, train

    import_packages(args.gym_packages)
    try:
        run = _run_spec(args)
        resolved = resolve(run)
    except ValueError as error:
        raise UsageError(str(error)) from error
    evaluation = (f"evaluated every {resolved.eval_freq} steps on {resolved.run.eval_episodes} episodes (seeds from "
                  f"{run.seed + run.eval_seed_offset})" if resolved.evaluates else "no evaluation (--eval-freq -1)")
    print(f"training {run.algo} on {resolved.run.env}, seed {run.seed}, {resolved.n_timesteps} steps, {evaluation} "
          f"(hyperparameters: '{resolved.entry}' entry of {resolved.spec.hyperparams_path()})")
    record = train(resolved.run, log_folder=args.log_folder, progress=args.progress, verbose=args.verbose,
                   num_threads=args.num_threads, command=args.command_line, resolved=resolved)
    final = record["final"]
    summary = (f"final evaluation: return {final['return_mean']:.2f}, success rate {_fmt(final['success_rate'])}, "
               f"task error {_fmt(final['task_error_mean'], 3)}" if final else "not evaluated (smc-zoo evaluate evaluates it)")
    print(f"done in {record['wall_time_s']:.1f} s: {record['timesteps']} steps, {record['episodes']} episodes; {summary}")
    print(f"saved in {record['run_dir']}")
    return 0


def _fmt(value: Any, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def cmd_evaluate(args: argparse.Namespace) -> int:
    from zoo.envs import import_packages
    from zoo.hyperparams import parse_kv
    from zoo.train import evaluate

    import_packages(args.gym_packages)
    try:
        result = evaluate(args.algo, args.env, args.log_folder, args.exp_id, args.episodes or 10, args.seed, args.load_best,
                          not args.stochastic, n_timesteps=args.n_timesteps,
                          reset_options=parse_kv(args.reset_options, "--reset-options"), video_episodes=args.video,
                          env_kwargs=parse_kv(args.env_kwargs, "--env-kwargs"))
    except ValueError as error:
        raise UsageError(str(error)) from error
    if result["note"]:
        print(f"note: {result['note']}")
    options = f", reset options {result['reset_options']}" if result["reset_options"] else ""
    options += f", env kwargs {result['env_kwargs']}" if args.env_kwargs else ""
    print(f"{result['model']}: {result['episodes']} episodes, {result['steps']} steps (seed {args.seed}{options})")
    print(f"  return       {result['return_mean']:.2f} +/- {result['return_std']:.2f}")
    print(f"  success rate {_fmt(result['success_rate'])}")
    print(f"  task error   {_fmt(result['task_error_mean'], 3)} +/- {_fmt(result['task_error_std'], 3)}")
    if result["video"]:
        video = result["video"]
        print(f"video: {video['path']} ({video['episodes']} episodes, {video['frames']} frames)")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from zoo import compare, report
    from zoo.envs import import_packages
    from zoo.hyperparams import parse_kv

    import_packages(args.gym_packages)
    if not 0 < args.success_threshold <= 1:
        raise UsageError(f"--success-threshold is a success rate in (0, 1], got {args.success_threshold}")
    if args.backend == "ray" and importlib.util.find_spec("ray") is None:
        raise UsageError(compare.RAY_MISSING)
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    try:
        runs = compare.plan(args.algos, args.envs, seeds, args.n_timesteps, args.eval_freq, args.eval_episodes,
                            parse_kv(args.hyperparams, "--hyperparams"), parse_kv(args.env_kwargs, "--env-kwargs"),
                            args.eval_seed_offset, parse_kv(args.reset_options, "--reset-options"), args.stop_at_success)
        budgets = sorted({(r.env, r.n_timesteps) for r in runs})
        print(f"{plural(len(runs), 'run')}: {', '.join(args.algos)} on {', '.join(e for e, _ in budgets)}, seeds {seeds}; budgets "
              + ", ".join(f"{e}: {n} steps" for e, n in budgets) + f"; backend {args.backend}, {args.n_jobs} at once")
        records = compare.run_all(runs, args.log_folder, args.backend, args.n_jobs, args.ray_address, not args.no_progress,
                                  args.overwrite, args.num_threads, command=args.command_line)
    except ValueError as error:
        raise UsageError(str(error)) from error
    failed = [r for r in records if r.get("status") != "finished"]
    written = report.build(args.log_folder, algos=args.algos, envs=list(dict.fromkeys(r.env for r in runs)), seeds=seeds,
                           threshold=args.success_threshold, reps=args.bootstrap_reps, seed=args.bootstrap_seed)
    print(f"{len(records) - len(failed)} of {plural(len(records), 'run')} finished"
          + (f", {len(failed)} failed (see the report)" if failed else ""))
    print(f"report: {written['report']}")
    return 1 if failed else 0


def cmd_adapt(args: argparse.Namespace) -> int:
    from zoo import adapt
    from zoo.envs import import_packages
    from zoo.hyperparams import parse_kv

    import_packages(args.gym_packages)
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    try:
        perturbation = parse_kv(args.perturbation, "--perturbation")
        specs = [adapt.AdaptSpec(algo=args.algo, env=args.env, perturbation=perturbation, nominal_episodes=args.nominal_episodes,
                                 perturbed_episodes=args.perturbed_episodes, seed=seed, hyperparams=parse_kv(args.hyperparams, "--hyperparams"),
                                 env_kwargs=parse_kv(args.env_kwargs, "--env-kwargs"), reset_options=parse_kv(args.reset_options, "--reset-options"))
                 for seed in seeds]
        plan = adapt.prepare(specs)
        print(f"adapt: {args.algo} on {plan.specs[0].env}, seeds {seeds}: {plural(args.nominal_episodes, 'nominal episode')}, then "
              f"{args.perturbed_episodes} with {perturbation} (hyperparameters: '{plan.resolved.entry}' entry of "
              f"{plan.resolved.spec.hyperparams_path()})")
        records = adapt.run_all(plan, args.log_folder, args.overwrite, args.progress, args.verbose, args.num_threads, args.command_line)
    except ValueError as error:
        raise UsageError(str(error)) from error
    failed = [r for r in records if r.get("status") != "finished"]
    for record in records:
        if record.get("status") != "finished":
            print(f"  seed {record['seed']}: failed ({record.get('error')}; see {os.path.join(record['run_dir'], 'error.txt')})")
            continue
        summary = record["summary"]
        first = summary["first_success_after_change"]
        print(f"  seed {record['seed']}: {summary['nominal_episodes']} nominal + {summary['perturbed_episodes']} perturbed episodes"
              + (" (kept from an earlier run)" if record.get("kept") else "")
              + f"; success rate last nominal {_fmt(summary['success_rate']['last_nominal'])}, first perturbed "
              f"{_fmt(summary['success_rate']['first_perturbed'])}, last perturbed {_fmt(summary['success_rate']['last_perturbed'])}; "
              + (f"first success after the change: perturbed episode {first['perturbed_episode']}" if first else "no success after the change")
              + (f"; adapt rule {summary['rule_adapt']['nominal']} / {summary['rule_adapt']['perturbed']}" if "rule_adapt" in summary else ""))
    if len(failed) < len(records):
        written = adapt.build_report(os.path.join(args.log_folder, adapt.ADAPT_DIR))
        print(f"report: {written['report']}")
    return 1 if failed else 0


def cmd_report(args: argparse.Namespace) -> int:
    from zoo import report

    try:
        written = report.build(args.log_folder, args.algos, args.envs, threshold=args.success_threshold, reps=args.bootstrap_reps,
                               seed=args.bootstrap_seed, write_report=args.command == "report")
    except ValueError as error:
        raise UsageError(str(error)) from error
    print(f"plots: {written['plots']}")
    if "report" in written:
        print(f"report: {written['report']}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from zoo.envs import import_packages
    from zoo.hyperparams import parse_kv
    from zoo.tune import tune

    import_packages(args.gym_packages)
    try:
        summary = tune(args.algo, args.env, args.n_trials, args.log_folder, args.n_timesteps, args.eval_freq, args.eval_episodes,
                       args.seed, args.sampler, args.pruner, args.n_startup_trials, parse_kv(args.env_kwargs, "--env-kwargs"),
                       args.num_threads, reset_options=parse_kv(args.reset_options, "--reset-options"))
    except ValueError as error:
        raise UsageError(str(error)) from error
    print(f"{summary['trials']} trials: {summary['complete']} finished, {summary['pruned']} pruned, {summary['failed']} failed")
    if "best_score" in summary:
        print(f"best: trial {summary['best_number']}, score {summary['best_score']:.2f}, {summary['best_params']}")
        print(f"entry to paste into the hyperparameter file: {os.path.join(summary['folder'], 'best.yml')}")
    return 0 if "best_score" in summary else 1


class _Tee:
    """Write to a stream and to a file at once (the benchmark's printout, kept in the log folder)."""

    def __init__(self, stream: Any, handle: Any) -> None:
        self.stream, self.handle = stream, handle

    def write(self, text: str) -> int:
        self.handle.write(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.handle.flush()
        self.stream.flush()


def cmd_bench(args: argparse.Namespace) -> int:
    import contextlib

    path = os.path.join(ROOT, "benchmarks", BENCHMARKS[args.which])
    if not os.path.exists(path):
        print(f"smc-zoo bench {args.which}: {path} does not exist; the benchmarks run from a source checkout of smc-gym.", file=sys.stderr)
        return 2
    # import by name from benchmarks/ (on sys.path, which spawned worker processes inherit)
    sys.path.insert(0, os.path.dirname(path))
    module = importlib.import_module(os.path.splitext(BENCHMARKS[args.which])[0])
    if not hasattr(module, "main"):
        print(f"smc-zoo bench {args.which}: {path} has no main(argv)", file=sys.stderr)
        return 2
    own = argparse.ArgumentParser(prog=f"smc-zoo bench {args.which}", add_help=False)
    _add_bench_options(own, defaults=False)
    given, rest = own.parse_known_args(args.args)  # the zoo's options, also when written after WHICH
    vars(args).update(vars(given))
    script_args = rest if args.write_docs else [*rest, "--no-write"]
    out_path = os.path.join(args.log_folder, "bench", f"{args.which}.txt")
    os.makedirs(os.path.dirname(out_path), exist_ok=True)
    with open(out_path, "w") as handle, contextlib.redirect_stdout(_Tee(sys.stdout, handle)):
        status = int(module.main(script_args) or 0)
    print(f"output: {out_path}" + ("" if args.write_docs else " (docs/benchmarks.md left alone; --write-docs updates it)"))
    if status:
        print(f"smc-zoo bench {args.which}: a target was missed (the script exits {status})"
              + ("" if args.check else "; exit status 0 all the same (--check makes a missed target exit 1)"))
    return 1 if status and args.check else 0


COMMANDS = {"list": cmd_list, "train": cmd_train, "evaluate": cmd_evaluate, "enjoy": cmd_evaluate, "compare": cmd_compare, "adapt": cmd_adapt,
            "report": cmd_report, "plot": cmd_report, "tune": cmd_tune, "bench": cmd_bench}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    args.command_line = "smc-zoo " + shlex.join(argv)
    try:
        return COMMANDS[args.command](args)
    except UsageError as error:
        parser.exit(2, f"smc-zoo {args.command}: error: {error}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
