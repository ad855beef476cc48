"""Environment throughput and memory benchmark, written into docs/benchmarks.md.

    python benchmarks/bench_envs.py [--duration 3] [--memory-steps 100000] [--no-write]
    python benchmarks/bench_envs.py --only-throughput   # state-mode steps/s against the reference envs only, printed

In one run on one machine:
- `import smc_envs` time: the median over fresh processes of the import alone (goal: under
  0.3 s; torch and MuJoCo are not imported by it);

and for each registered episodic task:
- `env.step` throughput through `gymnasium.make` (Gymnasium's `benchmark_step`: random
  actions, reset on episode end), against Gymnasium's `Reacher-v5` measured the same way
  and in turn with it, in short bursts (`alternating_rates`: the machine's speed may drift);
- the raw physics ceiling: `mj_step(model, data, nstep=frame_skip)` calls per second with
  random controls (what `env.step` would reach with zero Python overhead);
- for the manipulation tasks, the time their Python layer adds to the physics they run
  (goal: at most 25%), measured in their own run by timing their `mj_step` calls (see
  `time_in_mujoco`): a bare loop does not fly the thrown ball to its landing nor settle
  the poured particles, which the tasks must;
- pixel observations (64x64) and the bandit interface, for reference;
- memory: resident set size after the first 1,000 steps, and after 100,000 more steps
  and 1,000 resets, in a fresh process per task (camera tasks in pixel mode); the growth
  must stay under 5%.

Steps/s are measured with `obs_mode="state"` for every task (the default of the camera
tasks is their image). For the camera tasks (GazeForwardModel, HandEyeReach) also, in the
same run: pixel-observation steps/s at 64x64 and 128x128 against MuJoCo's own physics
and `mujoco.Renderer` doing the same work (the time inside `mj_step`, the scene update and
the render during the task's run: the same frames; goal: at least 0.9x), feature-mode
steps/s against Reacher-v5 (goal: at
least 0.8x, as for their state mode), and the cost per step at 64x64 of the ground-truth
flow (`info_flow=True`) and of the retinal warp (GazeForwardModel).
"""

from __future__ import annotations

import argparse
import datetime
import multiprocessing
import os
import platform
import statistics
import subprocess
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import psutil  # noqa: E402
from gymnasium.utils.performance import benchmark_step  # noqa: E402

import smc_envs  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REPORT = os.path.join(ROOT, "docs", "benchmarks.md")
START, END = "<!-- bench-envs:start -->", "<!-- bench-envs:end -->"
TARGET_RATIO = 0.9
CAMERA_TARGET_RATIO = 0.8  # camera tasks' state and feature modes against Reacher-v5 (they also project points and cast rays)
RENDER_TARGET_RATIO = 0.9  # camera tasks' pixel mode against a bare mujoco.Renderer loop
CAMERA_SIZES = (64, 128)
# Tasks measured against another Gymnasium env than Reacher-v5: name -> (reference env, target ratio in state mode).
# The manipulation tasks use Pusher-v5, Gymnasium's env with the same 7-joint arm.
SPEED_REFERENCES = {"Throw": ("Pusher-v5", 0.8), "Screw": ("Pusher-v5", 0.8), "Pour": ("Pusher-v5", 0.3)}
MAX_GROWTH = 0.05
MAX_PYTHON_SHARE = 0.25  # manipulation tasks: the Python layer may add at most this to the raw physics time
IMPORT_GOAL_S = 0.3
IMPORT_RUNS = 7
ALTERNATIONS = 5  # a task's steps/s against its reference env: this many short bursts of each, in turn


def import_time(runs: int = IMPORT_RUNS) -> tuple[float, float]:
    """Median seconds of `import smc_envs` in a fresh process (the import alone), and of the whole process."""
    code = "import time; start = time.perf_counter(); import smc_envs; print(time.perf_counter() - start)"
    imports, processes = [], []
    for _ in range(runs):
        start = time.perf_counter()
        result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
        processes.append(time.perf_counter() - start)
        imports.append(float(result.stdout.strip()))
    return statistics.median(imports), statistics.median(processes)


def alternating_rates(env: gym.Env, reference: gym.Env, duration: float, rounds: int = ALTERNATIONS) -> tuple[float, float]:
    """Steps/s of `env` and its ratio to `reference`'s, the two measured in turn in `rounds` bursts of `duration / rounds` s each.

    Each is Gymnasium's `benchmark_step`; the ratio is the median of the bursts' ratios. A machine whose speed drifts
    (a shared or throttled CPU: on 2026-12-25 the same env's steps/s differed by 1.6x between runs minutes apart) then
    slows both alike, where two measurements made minutes apart would not.
    """
    rates, ratios = [], []
    for burst in range(rounds):
        reference_rate = benchmark_step(reference, target_duration=duration / rounds, seed=burst)
        rates.append(benchmark_step(env, target_duration=duration / rounds, seed=burst))
        ratios.append(rates[-1] / reference_rate)
    return float(np.median(rates)), float(np.median(ratios))


def throughput(duration: float) -> dict[str, tuple[float, float]]:
    """Every episodic task's state-mode steps/s through gymnasium.make and its ratio to its reference env (`alternating_rates`)."""
    references = {reference: gym.make(reference) for reference in ["Reacher-v5", *sorted({env for env, _ in SPEED_REFERENCES.values()})]}
    return {f"SMC/{name}-v0": alternating_rates(gym.make(f"SMC/{name}-v0", obs_mode="state"), references[speed_goal(name)[0]], duration)
            for name in smc_envs.TASKS}


def speed_goal(name: str) -> tuple[str, float]:
    """The env a task's state-mode steps/s are compared to, and the ratio it must reach."""
    return SPEED_REFERENCES.get(name, ("Reacher-v5", CAMERA_TARGET_RATIO if is_camera_task(name) else TARGET_RATIO))


def raw_physics_rate(env_id: str, duration: float) -> float:
    """mj_step calls per second with nstep=frame_skip and random controls, reset every 200 calls."""
    env = gym.make(env_id)
    unwrapped = env.unwrapped
    model, data, frame_skip = unwrapped.model, unwrapped.data, unwrapped.frame_skip
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = model.actuator_ctrlrange.T
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < duration:
        for _ in range(200):
            data.ctrl[:] = rng.uniform(low, high)
            mujoco.mj_step(model, data, nstep=frame_skip)
        calls += 200
        env.reset()
    return calls / (time.perf_counter() - start)


def bandit_rate(env_id: str, duration: float) -> tuple[float, float]:
    """Bandit decisions per second and the episodic steps per second they amount to."""
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    decisions, steps, start = 0, 0, time.perf_counter()
    while time.perf_counter() - start < duration:
        _, _, _, _, info = env.step(env.action_space.sample())
        env.reset()
        decisions += 1
        steps += info["rollout_steps"]
    elapsed = time.perf_counter() - start
    return decisions / elapsed, steps / elapsed


def is_camera_task(name: str) -> bool:
    """Tasks whose observations are about a camera image (they declare an image size for every obs mode)."""
    from smc_envs.bandit import load_task_class

    return load_task_class(smc_envs.TASKS[name][0]).image_size_default is not None


def seeded_actions(env: gym.Env, count: int) -> list[np.ndarray]:
    """`count` random actions from the env's action space seeded with 0, drawn before any timing starts."""
    env.action_space.seed(0)
    return [env.action_space.sample() for _ in range(count)]


def run_steps(env: gym.Env, actions: list[np.ndarray], duration: float) -> tuple[int, float]:
    """Step `env` (reset with seed 0, and on every episode end) through `actions` until `duration` s have passed or the
    actions run out; return the steps taken and the seconds they took, resets included."""
    env.reset(seed=0)
    steps, start = 0, time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        steps += 1
        if terminated or truncated:
            env.reset()
        if steps % 64 == 0 and time.perf_counter() - start >= duration:
            break
    return steps, time.perf_counter() - start


def time_in_mujoco(env_id: str, duration: float, **make_kwargs) -> tuple[float, float, float]:
    """The task's steps/s with pre-drawn random actions (reset on episode end, resets timed too), and the fraction of its
    time spent inside MuJoCo's physics (`mujoco.mj_step`) and inside MuJoCo's renderer (`mujoco.Renderer.update_scene`
    and `.render`).

    Those calls are timed by wrapping them during this measurement only, so MuJoCo's share is
    measured on the task's own work: its own frames and models (re-drawn scenes included) and its
    own physics (the ball's flight to its landing, the particles' settling), under the same
    machine load as the rest of the step. Everything else counts as the task's layer, its
    `mj_forward` calls and visibility rays included (a bare loop would need the forward too, to
    draw the state at the step's end: counting it as the task's errs against the task).
    """
    env = gym.make(env_id, **make_kwargs)
    actions = seeded_actions(env, 200_000)
    run_steps(env, actions[:200], duration)  # warm-up
    inside = {"physics": 0.0, "render": 0.0}

    def timed(function, part):
        def call(*args, **kwargs):
            start = time.perf_counter()
            result = function(*args, **kwargs)
            inside[part] += time.perf_counter() - start
            return result
        return call

    plain = [(mujoco, "mj_step", "physics"), (mujoco.Renderer, "update_scene", "render"), (mujoco.Renderer, "render", "render")]
    originals = [getattr(owner, name) for owner, name, _ in plain]
    for (owner, name, part), original in zip(plain, originals):
        setattr(owner, name, timed(original, part))
    try:
        steps, elapsed = run_steps(env, actions, duration)
    finally:
        for (owner, name, _), original in zip(plain, originals):
            setattr(owner, name, original)
    env.close()
    return steps / elapsed, inside["physics"] / elapsed, inside["render"] / elapsed


def python_layer_share(env_id: str, duration: float) -> float:
    """The time the task's layer adds to the physics it runs, as a fraction of that physics time (state mode)."""
    _, physics, _ = time_in_mujoco(env_id, duration, obs_mode="state")
    return (1.0 - physics) / physics


def pixel_rates(env_id: str, size: int, duration: float) -> tuple[float, float]:
    """Pixel-obs steps/s of the task at `size` x `size`, and the steps/s of MuJoCo alone doing the same physics and frames
    (the task's steps over the time spent inside mj_step, the scene update and the render)."""
    rate, physics, render = time_in_mujoco(env_id, duration, obs_mode="pixels", width=size, height=size)
    return rate, rate / (physics + render)


def step_ms(env: gym.Env, duration: float) -> float:
    return 1e3 / benchmark_step(env, target_duration=duration, seed=0)


def camera_rows(name: str, reacher: gym.Env, duration: float) -> tuple[list[str], bool]:
    """The camera-task table's rows for one task (one per image size), and whether its targets are met."""
    from inspect import signature

    from smc_envs.bandit import load_task_class

    env_id = f"SMC/{name}-v0"
    parameters = signature(load_task_class(smc_envs.TASKS[name][0]).__init__).parameters
    features, features_ratio = alternating_rates(gym.make(env_id, obs_mode="features"), reacher, duration)
    plain = step_ms(gym.make(env_id, obs_mode="pixels"), duration)
    extras = [f"{option} +{step_ms(gym.make(env_id, obs_mode='pixels', **{option: True}), duration) - plain:.2f} ms"
              for option in ("info_flow", "retina") if option in parameters]
    features_met = features_ratio >= CAMERA_TARGET_RATIO
    rows, pixels_met = [], True
    for size in CAMERA_SIZES:
        pixels, bare = pixel_rates(env_id, size, duration)
        ratio = pixels / bare
        pixels_met &= ratio >= RENDER_TARGET_RATIO
        print(f"{env_id} {size}x{size}: pixels {pixels:,.0f} steps/s, MuJoCo alone {bare:,.0f} ({ratio:.2f}x); "
              f"features {features:,.0f} ({features_ratio:.2f}x Reacher-v5); {', '.join(extras)}", flush=True)
        first = size == CAMERA_SIZES[0]
        rows.append(f"| {env_id} | {size}x{size} | {pixels:,.0f} | {bare:,.0f} | {ratio:.3f} | "
                    f"{f'{features:,.0f} ({features_ratio:.2f}x)' if first else '-'} | {', '.join(extras) if first and extras else '-'} |")
    verdict = f"pixels {met_word(pixels_met)}, features {met_word(features_met)}"
    rows = [row + (f" {verdict} |" if i == 0 else " |") for i, row in enumerate(rows)]  # targets: per task
    return rows, pixels_met and features_met


def met_word(met: bool) -> str:
    return "met" if met else "**missed**"


def memory_probe(env_id: str, steps: int, resets: int, queue: multiprocessing.Queue, obs_mode: str | None = None) -> None:
    """In a fresh process: RSS after 1,000 steps, then after `steps` steps and `resets` resets."""
    process = psutil.Process()
    env = gym.make(env_id) if obs_mode is None else gym.make(env_id, obs_mode=obs_mode)
    env.reset(seed=0)
    env.action_space.seed(0)

    def run(n: int) -> None:
        for _ in range(n):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()

    run(1_000)
    before = process.memory_info().rss
    run(steps)
    for _ in range(resets):
        env.reset()
    after = process.memory_info().rss
    queue.put((before, after))


def measure_memory(env_id: str, steps: int, resets: int, obs_mode: str | None = None) -> tuple[float, float]:
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    process = context.Process(target=memory_probe, args=(env_id, steps, resets, queue, obs_mode))
    process.start()
    before, after = queue.get()
    process.join()
    return before / 2**20, after / 2**20


def machine_line() -> str:
    return (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"mujoco {mujoco.__version__}, gymnasium {gym.__version__}, numpy {np.__version__}, "
        f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}"
    )


def run(duration: float, memory_steps: int, memory_resets: int, tasks: list[str] | None = None) -> tuple[str, bool]:
    """Measure everything (the per-task rows for `tasks` only, default all); return the markdown section and whether every
    target is met."""
    import_s, process_s = import_time()
    import_met = import_s < IMPORT_GOAL_S
    print(f"import smc_envs: {import_s:.3f} s (median of {IMPORT_RUNS} fresh processes; whole process {process_s:.3f} s)", flush=True)
    reacher = benchmark_step(gym.make("Reacher-v5"), target_duration=duration, seed=0)
    reacher_raw = raw_physics_rate("Reacher-v5", duration)
    print(f"Reacher-v5: {reacher:,.0f} steps/s (raw {reacher_raw:,.0f})", flush=True)
    rows = [f"| Reacher-v5 (Gymnasium) | {reacher:,.0f} | 1.00 | {reacher_raw:,.0f} | - | - | - | - |"]
    references = {"Reacher-v5": gym.make("Reacher-v5")}
    for reference in sorted({env for env, _ in SPEED_REFERENCES.values()}):
        references[reference] = gym.make(reference)
        rate = benchmark_step(references[reference], target_duration=duration, seed=0)
        reference_raw = raw_physics_rate(reference, duration)
        print(f"{reference}: {rate:,.0f} steps/s (raw {reference_raw:,.0f})", flush=True)
        rows.append(f"| {reference} (Gymnasium) | {rate:,.0f} | 1.00 (x {reference}) | {reference_raw:,.0f} | - | - | - | - |")
    all_met = import_met
    camera = []
    for name in tasks or smc_envs.TASKS:
        env_id = f"SMC/{name}-v0"
        reference, target = speed_goal(name)
        sps, ratio = alternating_rates(gym.make(env_id, obs_mode="state"), references[reference], duration)
        raw = raw_physics_rate(env_id, duration)
        pixels = benchmark_step(gym.make(env_id, obs_mode="pixels"), target_duration=duration, seed=0)
        decisions, bandit_steps = bandit_rate(f"SMC/{name}Bandit-v0", duration)
        before, after = measure_memory(env_id, memory_steps, memory_resets, "pixels" if is_camera_task(name) else None)
        growth = after / before - 1.0
        verdicts = [f"steps/s {met_word(ratio >= target)}" + ("" if raw >= target * sps / ratio else
                                                                " (the raw physics alone is below it)")]
        verdicts.append(f"memory {met_word(growth <= MAX_GROWTH)}")
        met = ratio >= target and growth <= MAX_GROWTH
        if name in SPEED_REFERENCES:  # the manipulation tasks' goal: their layer adds at most MAX_PYTHON_SHARE to their physics
            python_share = python_layer_share(env_id, duration)
            met &= python_share <= MAX_PYTHON_SHARE
            verdicts.insert(1, f"Python layer {met_word(python_share <= MAX_PYTHON_SHARE)}")
        if is_camera_task(name):
            rows_of_task, camera_met = camera_rows(name, references["Reacher-v5"], duration)
            camera += rows_of_task
            all_met &= camera_met
        all_met &= met
        print(f"{env_id}: {sps:,.0f} steps/s ({ratio:.2f}x {reference}), raw {raw:,.0f}, pixels {pixels:,.0f}, "
              f"bandit {decisions:.1f}/s, RSS {before:.1f} -> {after:.1f} MiB ({growth:+.1%})", flush=True)
        rows.append(
            f"| {env_id} | {sps:,.0f} | {ratio:.2f}{'' if reference == 'Reacher-v5' else f' (x {reference})'} | {raw:,.0f}"
            f"{f' (Python +{python_share:.0%})' if name in SPEED_REFERENCES else ''} | {pixels:,.0f} | {decisions:,.1f} ({bandit_steps:,.0f} steps/s) "
            f"| {before:.1f} -> {after:.1f} ({growth:+.1%}) | {'all met' if met else ', '.join(verdicts)} |"
        )
    section = "\n".join([
        START,
        "## Environment throughput and memory",
        "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/bench_envs.py` on {machine_line()}.",
        f"Steps/s through `gymnasium.make` with random actions (Gymnasium's `benchmark_step`, {duration:g} s each), "
        f"with `obs_mode=\"state\"`; a task's steps/s and its ratio to its reference env (Reacher-v5, or Pusher-v5 where the "
        f"column says so) come from {ALTERNATIONS} bursts of {duration / ALTERNATIONS:g} s of each, the two in turn, the medians "
        "over the bursts (a drift in the machine's speed moves both alike); raw = `mj_step(nstep=frame_skip)` calls/s with random controls, the ceiling without Python "
        "(for the manipulation tasks, in brackets: the time their layer adds to the physics they run, measured in their own "
        "run by timing their `mj_step` calls, the ball's flight and the particles' settling included); pixels = "
        "`obs_mode=\"pixels\"` at 64x64 (software EGL); memory = resident set size after 1,000 steps -> after "
        f"{memory_steps:,} more steps and {memory_resets:,} resets, in a fresh process (camera tasks in pixel mode). "
        f"Targets: at least {TARGET_RATIO}x Reacher-v5 steps/s ({CAMERA_TARGET_RATIO}x for the camera tasks, which also "
        "project points and cast visibility rays every step; the manipulation tasks against Pusher-v5, Gymnasium's 7-joint arm: "
        + ", ".join(f"{name} {target}x" for name, (_, target) in SPEED_REFERENCES.items())
        + f", and the Python layer adding at most {MAX_PYTHON_SHARE:.0%} to their raw physics time), memory growth at most {MAX_GROWTH:.0%}.",
        "",
        f"`import smc_envs`: {import_s:.3f} s, the median of {IMPORT_RUNS} fresh processes timing the import alone "
        f"(goal: under {IMPORT_GOAL_S} s: {'met' if import_met else '**not met**'}; the whole `python -c \"import smc_envs\"` "
        f"process: {process_s:.3f} s). It imports neither torch nor MuJoCo: they load with the first task made.",
        "",
        "| env | steps/s | x Reacher-v5 | raw physics steps/s | pixel-obs steps/s | bandit decisions/s | RSS MiB | targets met |",
        "|---|---:|---:|---:|---:|---:|---:|:---:|",
        *rows,
        *([
            "",
            "### Camera tasks: pixels against MuJoCo's renderer, features, flow and retina",
            "",
            "Pixel-obs steps/s (pre-drawn random actions, resets included) against MuJoCo alone doing the same work: the "
            "task's steps over the time spent inside `mj_step`, `mujoco.Renderer.update_scene` and `.render` during the "
            "task's own run (timed by wrapping those calls: the same frames, pixel for pixel, and the same machine load; the "
            f"task's `mj_forward` and visibility rays count as the task's; goal: at least {RENDER_TARGET_RATIO}x); feature-mode steps/s against "
            f"Reacher-v5 (goal: at least {CAMERA_TARGET_RATIO}x); the extra cost per 64x64 pixel step of the ground-truth "
            "flow (`info_flow=True`: a depth and a segmentation render, the flow) and of the retinal warp (`retina=True`).",
            "",
            "| env | image | pixel-obs steps/s | MuJoCo alone steps/s | ratio | features steps/s (x Reacher-v5) | extra per step | targets met |",
            "|---|---|---:|---:|---:|---:|---|:---:|",
            *camera,
        ] if camera else []),
        END,
    ])
    return section, all_met


def write_section(section: str, start: str = START, end: str = END) -> None:
    """Replace the text between the markers `start` and `end` in docs/benchmarks.md (append if absent), and say so."""
    text = open(REPORT).read() if os.path.exists(REPORT) else "# Benchmarks\n\nEvery number here is written by a committed script; rerun it to refresh.\n"
    if start in text and end in text:
        text = text[: text.index(start)] + section + text[text.index(end) + len(end):]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    with open(REPORT, "w") as handle:
        handle.write(text)
    print(f"wrote {REPORT}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=3.0, help="seconds per throughput measurement")
    parser.add_argument("--memory-steps", type=int, default=100_000)
    parser.add_argument("--memory-resets", type=int, default=1_000)
    parser.add_argument("--no-write", action="store_true", help="print only, leave docs/benchmarks.md alone")
    parser.add_argument("--only-throughput", action="store_true", help="only state-mode steps/s against the reference envs, printed (writes nothing)")
    parser.add_argument("--tasks", nargs="+", choices=list(smc_envs.TASKS), help="measure these tasks only (with --no-write: "
                        "the docs' table covers every task)")
    args = parser.parse_args(argv)
    if args.tasks and not args.no_write:
        parser.error("--tasks measures a subset of the tasks; the docs' table needs them all: add --no-write")
    if args.only_throughput:
        all_met = True
        for env_id, (rate, ratio) in throughput(args.duration).items():
            reference, target = speed_goal(env_id.split("/")[1].split("-")[0])
            all_met &= ratio >= target
            print(f"{env_id}: {rate:,.0f} steps/s ({ratio:.2f}x {reference}; goal {target}x)")
        return 0 if all_met else 1
    section, all_met = run(args.duration, args.memory_steps, args.memory_resets, args.tasks)
    if not args.no_write:
        write_section(section)
    return 0 if all_met else 1


if __name__ == "__main__":
    sys.exit(main())
