"""What the visual forward model learns from its own gaze shifts (thesis paper A), over seeds.

    python benchmarks/visual_forward_model.py [--seeds 0 1 2] [--jobs 2] [--shifts 200] [--no-write]
    python benchmarks/visual_forward_model.py --matches [--no-write]

In one run, on one machine, written into docs/benchmarks.md with a plot
(docs/images/bench_visual_forward_model.png); each seed and image kind is a separate,
single-threaded process:
1. Training: `smc_agents.VisualForwardModel` with its default settings watches random gaze
   shifts (commands uniform in [-1, 1]^2, seeded) in SMC/GazeForwardModel-v0, 10 shifts an
   episode (a re-drawn scene each), learning from ORB feature matches between each image
   pair; plain images and, separately, retinal ones (`retina=True`).
2. Endpoint error: after 25, 50, 100 and 200 shifts, the predicted dense flow against the
   ground-truth flow (`info_flow=True`) on 10 held-out shifts (episode seeds 5000-5009, one
   fixed command each): the mean over every pixel of |predicted - true| in pixels (retinal:
   over the retinal pixels that see the plain image). Goal: under 1 pixel at 64x64 after at
   most 200 shifts.
3. Externally moving pixels (plain, after training): 20 shifts with the moving ball
   (`external_motion=True`, seeds 6000-6019, random commands); the pixels the model flags
   (`external_motion`) against `info["external_mask"]`, pooled: precision and recall. Goal: both
   at least 0.9.
4. Saccades (plain, after training): 30 episodes of SMC/GazeForwardModelBandit-v0 (seeds
   7000-7029); the target is found in the image as its red blob, the command is the model's
   `saccade` to it; success = within 2 degrees. Goal: at least 90%. The zero action, for scale.
The evaluation seeds (5000-7029) were not used while developing the model (the tests use
others).

`--matches` measures the samples the model learns from, in a section of its own: for 50 random
gaze shifts (seeds 8000-8049, a seeded command each), `smc_envs.vision.match_flow_samples`
between the images before and after, ORB and SIFT, plain and retinal, each sample's
displacement against the ground-truth flow at its pixel (`info_flow=True`): samples per shift,
the outlier rate (error over 1 pixel, and over 3) and the median error, after the ratio test
alone and after the RANSAC filter.
"""

from __future__ import annotations

import argparse
import datetime
import multiprocessing
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import smc_envs  # noqa: E402, F401
from smc_agents.visual_forward_model import VisualForwardModel  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_envs import write_section  # noqa: E402

START, END = "<!-- bench-visual-forward-model:start -->", "<!-- bench-visual-forward-model:end -->"
GAZE, GAZE_BANDIT = "SMC/GazeForwardModel-v0", "SMC/GazeForwardModelBandit-v0"
CHECKPOINTS = (25, 50, 100, 200)
EPE_SEEDS, EXTERNAL_SEEDS, SACCADE_SEEDS = range(5000, 5010), range(6000, 6020), range(7000, 7030)
PLOT = os.path.join(ROOT, "docs", "images", "bench_visual_forward_model.png")
MATCH_START, MATCH_END = "<!-- bench-flow-matches:start -->", "<!-- bench-flow-matches:end -->"
MATCH_SEEDS = range(8000, 8050)


def red_blob(image: np.ndarray) -> np.ndarray | None:
    """Centre (u, v) of the red pixels: the gaze task's target is its only red thing."""
    v, u = np.nonzero((image[..., 0] > 150) & (image[..., 1] < 80) & (image[..., 2] < 80))
    return np.array([u.mean(), v.mean()]) if len(u) else None


def endpoint_error(model: VisualForwardModel, retina: bool) -> float:
    """Mean |predicted - true flow| (pixels) over the held-out shifts' pixels."""
    env = gym.make(GAZE, info_flow=True, retina=retina)
    commands = np.random.default_rng(12345).uniform(-1, 1, size=(len(EPE_SEEDS), 2))
    errors = []
    for seed, command in zip(EPE_SEEDS, commands):
        env.reset(seed=seed)
        truth = env.step(command)[4]["flow"]
        error = np.linalg.norm(model.wrap(model.predict_flow(command) - truth), axis=-1)
        if retina:  # only the retinal pixels that see the plain image have a flow
            sources = env.unwrapped.retina.pixel_sources()
            error = error[(sources >= -0.5).all(axis=-1) & (sources[..., 0] <= 63.5) & (sources[..., 1] <= 63.5)]
        errors.append(float(error.mean()))
    env.close()
    return float(np.mean(errors))


def external_scores(model: VisualForwardModel) -> tuple[int, int, int]:
    env = gym.make(GAZE, info_flow=True, external_motion=True)
    commands = np.random.default_rng(54321).uniform(-1, 1, size=(len(EXTERNAL_SEEDS), 2))
    hits = false_alarms = misses = 0
    for seed, command in zip(EXTERNAL_SEEDS, commands):
        before, _ = env.reset(seed=seed)
        after, _, _, _, info = env.step(command)
        flagged, truth = model.external_motion(before, after, command), info["external_mask"]
        hits += int((flagged & truth).sum())
        false_alarms += int((flagged & ~truth).sum())
        misses += int((~flagged & truth).sum())
    env.close()
    return hits, false_alarms, misses


def saccade_success(model: VisualForwardModel | None) -> float:
    """Success rate on the gaze bandit of the model's saccade to the red blob (None: the zero action)."""
    bandit = gym.make(GAZE_BANDIT)
    successes = []
    for seed in SACCADE_SEEDS:
        image, _ = bandit.reset(seed=seed)
        point = red_blob(image)
        command = model.saccade(point) if model is not None and point is not None else np.zeros(2)
        successes.append(bool(bandit.step(command[None])[4]["is_success"]))
    bandit.close()
    return float(np.mean(successes))


def task(seed: int, retina: bool, shifts: int) -> dict:
    import torch

    torch.set_num_threads(1)
    env = gym.make(GAZE, retina=retina, max_episode_steps=10**6)
    model = VisualForwardModel(retina=retina, seed=seed)
    rng = np.random.default_rng(seed)
    image, _ = env.reset(seed=100_000 + 1000 * seed)
    curve, start = [], time.perf_counter()
    for shift in range(1, shifts + 1):
        command = rng.uniform(-1, 1, size=2)
        after, *_ = env.step(command)
        model.observe(image, after, command)
        image = after if shift % 10 else env.reset(seed=100_000 + 1000 * seed + shift)[0]
        if shift in CHECKPOINTS or shift == shifts:
            curve.append({"shifts": shift, "epe": endpoint_error(model, retina), "points": model.n_points,
                          "train_s": time.perf_counter() - start})
            print(f"seed {seed} {'retinal' if retina else 'plain'}: {shift} shifts, endpoint error {curve[-1]['epe']:.2f} px, "
                  f"{model.n_points} samples stored", flush=True)
    env.close()
    result = {"seed": seed, "retina": retina, "curve": curve, "counts": dict(model.counts)}
    if not retina:
        result["external"] = external_scores(model)
        result["saccade"] = saccade_success(model)
        print(f"seed {seed}: external motion {result['external']}, saccade success {result['saccade']:.0%}", flush=True)
    return result


def _run(arguments: tuple) -> dict:
    return task(*arguments)


def plot(results: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5.5, 3.5))
    for retina, colour in ((False, "tab:blue"), (True, "tab:orange")):
        curves = [r["curve"] for r in results if r["retina"] == retina]
        if not curves:
            continue
        shifts = [point["shifts"] for point in curves[0]]
        errors = np.array([[point["epe"] for point in curve] for curve in curves])
        axis.plot(shifts, errors.mean(axis=0), "o-", color=colour, label=f"{'retinal' if retina else 'plain'} (mean of {len(curves)} seeds)")
        axis.fill_between(shifts, errors.min(axis=0), errors.max(axis=0), color=colour, alpha=0.2)
    axis.axhline(1.0, color="grey", linestyle="--", label="goal: 1 pixel")
    axis.set_xlabel("gaze shifts of training")
    axis.set_ylabel("flow endpoint error (pixels, 64x64)")
    axis.set_yscale("log")
    axis.legend()
    figure.tight_layout()
    figure.savefig(PLOT, dpi=110)


def section(results: list[dict], args: argparse.Namespace, minutes: float) -> str:
    lines = [START, "## Visual forward model (paper A)", "",
             f"Measured {datetime.date.today().isoformat()} by `python benchmarks/visual_forward_model.py --seeds "
             f"{' '.join(map(str, args.seeds))} --shifts {args.shifts}` ({minutes:.0f} min, {args.jobs} tasks at once, one thread each). "
             "VisualForwardModel with its default settings learning from ORB matches of its own random gaze shifts in "
             "SMC/GazeForwardModel-v0 (64x64); evaluation seeds 5000-7029, not used while developing.", "",
             "![Flow endpoint error against gaze shifts](images/bench_visual_forward_model.png)", "",
             "Mean flow endpoint error on 10 held-out shifts (pixels; per seed, mean over seeds):", "",
             "| images | " + " | ".join(f"{s} shifts" for s in CHECKPOINTS if s <= args.shifts) + " | samples stored | training time (s) |",
             "|---|" + "---:|" * (len([s for s in CHECKPOINTS if s <= args.shifts]) + 2)]
    for retina in (False, True):
        group = [r for r in results if r["retina"] == retina]
        cells = []
        for index in range(len(group[0]["curve"])):
            values = [r["curve"][index]["epe"] for r in group]
            cells.append(f"{np.mean(values):.2f} ({', '.join(f'{v:.2f}' for v in values)})")
        lines.append(f"| {'retinal' if retina else 'plain'} | " + " | ".join(cells)
                     + f" | {np.mean([r['curve'][-1]['points'] for r in group]):.0f} | {np.mean([r['curve'][-1]['train_s'] for r in group]):.0f} |")
    plain = [r for r in results if not r["retina"]]
    hits, false_alarms, misses = (sum(r["external"][i] for r in plain) for i in range(3))
    precision, recall = hits / max(hits + false_alarms, 1), hits / max(hits + misses, 1)
    saccades = ", ".join(f"{r['saccade']:.0%}" for r in plain)
    final = {retina: np.mean([r["curve"][-1]["epe"] for r in results if r["retina"] == retina]) for retina in (False, True)}
    lines += ["", f"Goal (under 1 pixel after at most 200 shifts): plain {final[False]:.2f} px, "
              f"{'met' if final[False] < 1 else '**not met**'}; retinal {final[True]:.2f} px, {'met' if final[True] < 1 else '**not met**'}.",
              "", f"Externally moving pixels after {args.shifts} shifts (plain, 20 shifts with the moving ball, pooled over seeds): "
              f"precision {precision:.2f}, recall {recall:.2f} (goal: both at least 0.9: "
              f"{'met' if min(precision, recall) >= 0.9 else '**not met**'}).",
              "", f"Saccades to the red target on SMC/GazeForwardModelBandit-v0 after {args.shifts} shifts (30 episodes): "
              f"{saccades} per seed (goal: at least 90%: "
              f"{'met' if min(r['saccade'] for r in plain) >= 0.9 else '**not met**'}); the zero action: {saccade_success(None):.0%}.",
              END]
    return "\n".join(lines)


def bilinear(field: np.ndarray, points: np.ndarray) -> np.ndarray:
    """`field` (H, W, C) at sub-pixel (u, v) `points` (N, 2), bilinearly, clamped to the image."""
    height, width = field.shape[:2]
    u, v = np.clip(points[:, 0], 0, width - 1), np.clip(points[:, 1], 0, height - 1)
    u0, v0 = np.minimum(np.floor(u).astype(int), width - 2), np.minimum(np.floor(v).astype(int), height - 2)
    du, dv = (u - u0)[:, None], (v - v0)[:, None]
    return ((1 - du) * (1 - dv) * field[v0, u0] + du * (1 - dv) * field[v0, u0 + 1]
            + (1 - du) * dv * field[v0 + 1, u0] + du * dv * field[v0 + 1, u0 + 1])


def match_errors(detector: str, retina: bool, ransac: bool) -> tuple[np.ndarray, int]:
    """Every match sample's |displacement - true displacement| (pixels) over the MATCH_SEEDS shifts, and the number of shifts.

    The true displacement of a sample at p: p + flow(p), the plain ground-truth flow interpolated
    there; for retinal images p is taken to plain coordinates and the end back to retinal ones
    (the retinal flow itself changes too fast near the fovea to interpolate)."""
    from smc_envs.vision import match_flow_samples

    plain_env = gym.make(GAZE, info_flow=True)
    env = gym.make(GAZE, retina=True) if retina else plain_env
    warp = env.unwrapped.retina
    commands = np.random.default_rng(8000).uniform(-1, 1, size=(len(MATCH_SEEDS), 2))
    errors = []
    for seed, command in zip(MATCH_SEEDS, commands):
        before, _ = env.reset(seed=seed)
        after, _, _, _, info = env.step(command)
        if retina:
            plain_env.reset(seed=seed)
            info = plain_env.step(command)[4]
        samples = match_flow_samples(before, after, command, detector, ransac_threshold=1.5 if ransac else 1e9, retina=warp)
        if retina:
            start = warp.from_retina(samples.points)
            truth = warp.wrap_angle(warp.to_retina(start + bilinear(info["flow"], start)) - samples.points)
            offset = warp.wrap_angle(samples.displacements - truth)
        else:
            offset = samples.displacements - bilinear(info["flow"], samples.points)
        errors.append(np.linalg.norm(offset, axis=1))
    env.close()
    plain_env.close()
    return np.concatenate(errors), len(MATCH_SEEDS)


def match_section() -> str:
    lines = [MATCH_START, "### Feature-match samples against the ground-truth flow", "",
             f"Measured {datetime.date.today().isoformat()} by `python benchmarks/visual_forward_model.py --matches`: "
             f"`smc_envs.vision.match_flow_samples` on {len(MATCH_SEEDS)} random gaze shifts of SMC/GazeForwardModel-v0 "
             "(64x64, seeds 8000-8049), each sample's displacement against the ground-truth one (the plain flow, interpolated at "
             "the sample's point; for retinal images at its plain point, mapped back). Outliers: "
             "samples more than 1 (3) pixels off. The RANSAC filter is the default (a homography, 1.5 pixels); "
             "\"ratio test only\" turns it off.", "",
             "| detector | images | filter | samples per shift | outliers > 1 px | outliers > 3 px | median error (px) |",
             "|:---|:---|:---|---:|---:|---:|---:|"]
    for detector in ("orb", "sift"):
        for retina in (False, True):
            for ransac in (False, True):
                errors, shifts = match_errors(detector, retina, ransac)
                lines.append(f"| {detector.upper()} | {'retinal' if retina else 'plain'} | {'RANSAC' if ransac else 'ratio test only'} | "
                             f"{len(errors) / shifts:.1f} | {np.mean(errors > 1):.1%} | {np.mean(errors > 3):.1%} | {np.median(errors):.2f} |")
    lines.append(MATCH_END)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--shifts", type=int, default=200)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--matches", action="store_true", help="only the match samples' outlier rates, in a section of their own")
    args = parser.parse_args(argv)
    if args.matches:
        text = match_section()
        print(text)
        if not args.no_write:
            write_section(text, MATCH_START, MATCH_END)
        return 0
    start = time.perf_counter()
    tasks = [(seed, retina, args.shifts) for retina in (False, True) for seed in args.seeds]
    with multiprocessing.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
        results = pool.map(_run, tasks, chunksize=1)
    text = section(results, args, (time.perf_counter() - start) / 60)
    print(text)
    if not args.no_write:
        plot(results)
        write_section(text, START, END)
        print(f"wrote {PLOT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
