"""GP core and GP-MPC benchmark, written into docs/benchmarks.md.

    python benchmarks/bench_gp.py [--repeats 30] [--no-write]

In one run on one machine:
- latency of one query's predictive mean + variance + their input gradients, at
  N = 100, 300, 1000 training points (d = 9 inputs, D = 6 outputs, as GP-MPC's ArmDynamics
  model): ours (analytic), GPyTorch's exact GP (autograd for the input gradients, one
  model per output) and scikit-learn (mean + std only: it has no input gradients);
- adding one point: our rank-1 (bordered Cholesky) append against a full refactor;
- GP-MPC decision latency with a 500-point model on SMC/ArmDynamics-v0;
- peak resident memory of a GP-MPC run held at a 1,000-point dataset cap, in a fresh process.
Goals: at least 5x faster than GPyTorch at every N; decisions under 50 ms at N = 500;
memory bounded by the cap and under 1 GiB at N = 1000.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import multiprocessing
import os
import platform
import resource
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
from bench_envs import write_section  # noqa: E402

START, END = "<!-- bench-gp:start -->", "<!-- bench-gp:end -->"
INPUTS, OUTPUTS = 9, 6


def best_time(function, repeats: int) -> float:
    """Median of `repeats` timings of function() in seconds, after one warm-up call."""
    function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def machine_speed_ms() -> float:
    """Median time of a float64 500x500 Cholesky (numpy's BLAS): a yardstick for comparing runs on different machines or days."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(500, 500))
    spd = a @ a.T + 500 * np.eye(500)
    return 1e3 * best_time(lambda: np.linalg.cholesky(spd), 50)


def data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, INPUTS))
    Y = np.stack([np.sin(X @ rng.normal(size=INPUTS)) for _ in range(OUTPUTS)], axis=1) + 0.01 * rng.normal(size=(n, OUTPUTS))
    return X, Y


def ours(n: int, repeats: int) -> tuple[float, float, float]:
    """(query, append, refactor) seconds for our ExactGP."""
    from smc_agents.gp import ExactGP

    X, Y = data(n + 1)
    gp = ExactGP(INPUTS, OUTPUTS)
    gp.set_hyperparameters(np.zeros((OUTPUTS, INPUTS)), np.zeros(OUTPUTS), np.full(OUTPUTS, np.log(1e-3)))
    gp.set_data(X[:n], Y[:n])
    query = X[n:] + 0.01
    latency = best_time(lambda: gp.predict_with_grad(query), repeats)

    only_append = []
    for _ in range(max(repeats // 3, 3)):
        start = time.perf_counter()
        gp.append(X[n], Y[n])
        only_append.append(time.perf_counter() - start)
        gp.remove(n)  # back to n points; the removal is not timed
    refactor = best_time(lambda: gp.set_data(X[: n + 1], Y[: n + 1]), max(repeats // 5, 3))
    return latency, float(np.median(only_append)), refactor


def gpytorch_latency(n: int, repeats: int) -> float:
    """One query's mean + variance + input gradients with GPyTorch exact GPs (one per output)."""
    import gpytorch

    X, Y = data(n + 1)
    train_x = torch.tensor(X[:n])
    models = []
    for o in range(OUTPUTS):
        likelihood = gpytorch.likelihoods.GaussianLikelihood()

        class Exact(gpytorch.models.ExactGP):
            def __init__(self):
                super().__init__(train_x, torch.tensor(Y[:n, o]), likelihood)
                self.mean_module = gpytorch.means.ConstantMean()
                self.covar_module = gpytorch.kernels.ScaleKernel(gpytorch.kernels.RBFKernel(ard_num_dims=INPUTS))

            def forward(self, x):
                return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

        model = Exact().double()
        model.eval()
        likelihood.eval()
        models.append(model)
    query = torch.tensor(X[n:] + 0.01)

    def predict():
        x = query.clone().requires_grad_(True)
        for model in models:
            posterior = model(x)
            mean, var = posterior.mean, posterior.variance
            torch.autograd.grad(mean.sum(), x, retain_graph=True)
            torch.autograd.grad(var.sum(), x)

    return best_time(predict, repeats)


def sklearn_latency(n: int, repeats: int) -> float:
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    X, Y = data(n + 1)
    models = []
    for o in range(OUTPUTS):
        kernel = ConstantKernel(1.0, "fixed") * RBF(np.ones(INPUTS), "fixed") + WhiteKernel(1e-3, "fixed")
        models.append(GaussianProcessRegressor(kernel, optimizer=None).fit(X[:n], Y[:n, o]))
    query = X[n:] + 0.01
    return best_time(lambda: [model.predict(query, return_std=True) for model in models], repeats)


def arm_agent(points: int, seed: int = 0, max_points: int | None = None):
    """A GP-MPC agent on SMC/ArmDynamics-v0 whose model holds `points` babbling transitions."""
    import gymnasium as gym
    from stable_baselines3.common.logger import configure

    import smc_envs  # noqa: F401
    from smc_agents.gp_mpc import GPMPC

    env = gym.make("SMC/ArmDynamics-v0")
    agent = GPMPC(env, seed=seed, max_points=max_points or points)
    agent.set_logger(configure(None, []))
    rng = np.random.default_rng(seed)
    states, actions, next_states = [], [], []
    obs, _ = env.reset(seed=seed)
    while len(states) < points:
        action = rng.uniform(-0.6, 0.6, 3)
        next_obs, _, terminated, truncated, _ = env.step(action)
        states.append(obs), actions.append(action), next_states.append(next_obs)
        obs = next_obs if not (terminated or truncated) else env.reset()[0]
    agent.model.fit(np.array(states), np.array(actions), np.array(next_states), agent._cost, rng, n_restarts=0, max_fit_points=200)
    return agent, env


def decision_latency(points: int, decisions: int) -> tuple[float, float]:
    """Median and 95th percentile of GP-MPC decision time (seconds)."""
    agent, env = arm_agent(points)
    obs, _ = env.reset(seed=1)
    times = []
    with contextlib.closing(agent.env):  # the agent wraps `env`: this closes it
        for step in range(decisions):
            start = time.perf_counter()
            action, _ = agent.predict(obs, episode_start=np.array([step == 0]))
            times.append(time.perf_counter() - start)
            obs, *_ = env.step(action)
    return float(np.median(times)), float(np.percentile(times, 95))


def memory_probe(cap: int, extra: int, queue) -> None:
    """Fill a GP-MPC model to its cap, then run `extra` more observe + decide steps; report peak RSS."""
    agent, env = arm_agent(min(cap, 200), max_points=cap)
    agent.model.data.variance_threshold = -1.0  # every point "lacks data": the set grows to the cap
    obs, _ = env.reset(seed=2)
    sizes = []
    with contextlib.closing(agent.env):  # the agent wraps `env`: this closes it
        for step in range(cap - 200 + extra):
            action = agent.rng.uniform(-0.6, 0.6, 3) if step % 10 else agent.predict(obs)[0]
            next_obs, _, terminated, truncated, _ = env.step(action)
            agent.model.observe(obs, np.asarray(action, float), next_obs)
            sizes.append(agent.model.n_points)
            obs = next_obs if not (terminated or truncated) else env.reset()[0]
    queue.put((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, max(sizes), sizes[-1]))


def peak_memory(cap: int, extra: int) -> tuple[float, int, int]:
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    process = context.Process(target=memory_probe, args=(cap, extra, queue))
    process.start()
    result = queue.get()
    process.join()
    return result


def run(repeats: int) -> str:
    torch.set_num_threads(1)
    load = os.getloadavg()[0]  # before this run's own work: whether something else was using the cores
    yardstick = machine_speed_ms()
    rows = []
    for n in (100, 300, 1000):
        latency, append, refactor = ours(n, repeats)
        torch_latency = gpytorch_latency(n, max(repeats // 3, 5))
        sk_latency = sklearn_latency(n, repeats)
        print(f"N={n}: ours {latency * 1e3:.3f} ms, GPyTorch {torch_latency * 1e3:.2f} ms ({torch_latency / latency:.0f}x), "
              f"sklearn (no gradients) {sk_latency * 1e3:.2f} ms; append {append * 1e3:.2f} ms vs refactor {refactor * 1e3:.1f} ms", flush=True)
        rows.append(f"| {n} | {latency * 1e3:.3f} | {torch_latency * 1e3:.2f} | {torch_latency / latency:.0f}x | {sk_latency * 1e3:.2f} "
                    f"| {append * 1e3:.2f} | {refactor * 1e3:.1f} | {refactor / append:.0f}x |")
    median, p95 = decision_latency(500, 40)
    print(f"GP-MPC decision at N=500: median {median * 1e3:.1f} ms, p95 {p95 * 1e3:.1f} ms", flush=True)
    memory, largest, final = peak_memory(1000, 300)
    print(f"GP-MPC peak RSS at cap 1000: {memory:.0f} MiB (largest dataset {largest}, final {final})", flush=True)
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, torch {torch.__version__} (1 thread)"
    return "\n".join([
        START,
        "## GP core and GP-MPC",
        "",
        f"Measured {datetime.date.today().isoformat()} by `python benchmarks/bench_gp.py` on {machine}. "
        f"One query's predictive mean, variance and their input gradients, d = {INPUTS}, D = {OUTPUTS} outputs, float64, "
        "median of repeated calls. GPyTorch: exact GP per output, input gradients by autograd. scikit-learn: mean + std "
        "only (it has no input gradients), for scale. Goal: ours at least 5x faster than GPyTorch at every N. "
        f"Machine yardstick: a float64 500x500 Cholesky took {yardstick:.2f} ms; 1-minute load average at the start {load:.1f}. "
        "Timings scale with the yardstick from run to run: compare ratios, or runs with similar yardsticks.",
        "",
        "| N | ours ms | GPyTorch ms | GPyTorch / ours | scikit-learn ms (no grad) | rank-1 append ms | full refactor ms | refactor / append |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
        f"GP-MPC decision latency, 500-point model on SMC/ArmDynamics-v0 (default settings: horizon 8, 10 L-BFGS-B evaluations): "
        f"median **{median * 1e3:.1f} ms**, 95th percentile {p95 * 1e3:.1f} ms (goal: under 50 ms).",
        "",
        f"GP-MPC peak resident memory with the dataset held at its cap of 1,000 points (300 steps past the cap): "
        f"**{memory:.0f} MiB** (largest dataset {largest}, final {final}; goal: bounded by the cap, under 1 GiB).",
        END,
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    section = run(args.repeats)
    if not args.no_write:
        write_section(section, START, END)
    return 0


if __name__ == "__main__":
    sys.exit(main())
