"""Generate the env pages in docs/envs/ from the task classes' docstrings and signatures.

    python docs/generate.py           # write every page and its rendered picture
    python docs/generate.py --check   # fail if a page is stale (what the tests do)

A page is the class docstring (Gymnasium's env-page sections) with a header table of the
spaces and ids, and the "## Arguments" section filled with a table built from the
constructor's signature and its docstring's `Args:` entries, so defaults can't drift.
"""

from __future__ import annotations

import argparse
import inspect
import os
import re
import sys
import textwrap

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402

import smc_envs  # noqa: E402
from smc_envs.bandit import BanditEnv, load_task_class  # noqa: E402

DOCS_DIR = os.path.dirname(os.path.abspath(__file__))
ENV_DIR = os.path.join(DOCS_DIR, "envs")
IMAGE_SIZE = (480, 320)  # width, height of the page picture


def snake_case(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def parse_args_section(docstring: str | None) -> dict[str, str]:
    """Google-style `Args:` entries of a docstring: name -> one-line description."""
    descriptions: dict[str, str] = {}
    lines = inspect.cleandoc(docstring or "").splitlines()
    inside, current = False, None
    for line in lines:
        if line.strip() == "Args:":
            inside = True
            continue
        if inside:
            if line and not line.startswith(" "):
                break
            match = re.match(r"^\s{4}(\*{0,2}\w+(?:,\s*\w+)*):\s*(.*)$", line)  # "name:" or "a, b, c:" (one entry for several)
            if match:
                current = match.group(1)
                descriptions[current] = match.group(2).strip()
            elif current and line.strip():
                descriptions[current] += " " + line.strip()
    for names in [key for key in descriptions if "," in key]:  # the first name carries the entry, the others point to it
        first, *others = (name.strip() for name in names.split(","))
        descriptions.setdefault(first, f"{', '.join(f'`{n}`' for n in (first, *others))}: {descriptions[names]}")
        for name in others:
            descriptions.setdefault(name, f"see `{first}`")
    return descriptions


def format_default(value: object) -> str:
    if isinstance(value, dict):
        return "see code" if value else "{}"
    return f"`{value!r}`"


def arguments_table(cls: type) -> str:
    """Markdown table of a constructor's parameters: name, type, default, description."""
    signature = inspect.signature(cls.__init__)
    descriptions = parse_args_section(cls.__init__.__doc__ or cls.__doc__)
    rows = ["| Parameter | Type | Default | Description |", "|---|---|---|---|"]
    for name, parameter in signature.parameters.items():
        if parameter.kind == parameter.VAR_KEYWORD and f"**{name}" in descriptions:
            rows.append(f"| `**{name}` | | | {descriptions[f'**{name}']} |")
            continue
        if name == "self" or parameter.kind in (parameter.VAR_KEYWORD, parameter.VAR_POSITIONAL):
            continue
        annotation = parameter.annotation if isinstance(parameter.annotation, str) else getattr(parameter.annotation, "__name__", str(parameter.annotation))
        default = "required" if parameter.default is parameter.empty else format_default(parameter.default)
        cells = (f"`{name}`", f"`{annotation}`", default, descriptions.get(name, ""))
        rows.append("| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |")  # `int | None` must not split a cell
    return "\n".join(rows)


# A change of the bandit interface every task shares (smc_envs.bandit), appended to every env page's Version History.
BANDIT_HISTORY = """\
- v0, changed 2026-12-18 (unreleased, so the ids stay v0), the bandit `SMC/<Task>Bandit-v0` with image or feature
  observations: the observation is rendered once, after the rollout's last step, not after every step (the same
  images, 2-3x faster trials).
- v0, changed 2026-12-20: a bandit rollout with image or feature observations that goes unstable
  (`info["sim_unstable"]`) returns the image of its last stable step again, as before 2026-12-18 and as the
  episodic env does (from 2026-12-18 it returned the trial's first image)."""


def env_page(name: str) -> str:
    """The markdown page of task `name` (a key of smc_envs.TASKS)."""
    entry_point, _ = smc_envs.TASKS[name]
    cls = load_task_class(entry_point)
    env_id, bandit_id = f"SMC/{name}-v0", f"SMC/{name}Bandit-v0"
    env, bandit = gym.make(env_id), gym.make(bandit_id)
    spec = gym.spec(env_id)
    expert_gif = (f"\n![the scripted expert](../images/{snake_case(name)}_expert.gif)\n\n"
                  "The scripted expert (`smc_envs.experts`) on seed 0.\n") if has_expert(name) else ""
    header = textwrap.dedent(
        f"""\
        # {name}

        ![{name}](../images/{snake_case(name)}.png)

        | | |
        |---|---|
        | Action Space | `{env.action_space}` |
        | Observation Space | `{env.observation_space}` |
        | import | `gymnasium.make("{env_id}")` |
        | Episode length | {spec.max_episode_steps} steps, `dt` = {env.unwrapped.dt:g} s |
        | Bandit | `gymnasium.make("{bandit_id}")`, action `{bandit.action_space}` |
        """
    )
    env.close()
    bandit.close()
    picture = f"![{name}](../images/{snake_case(name)}.png)\n"
    header = header.replace(picture, picture + expert_gif, 1)
    body = inspect.cleandoc(cls.__doc__)
    arguments = (
        "## Arguments\n"
        f"`gymnasium.make(\"{env_id}\", **kwargs)` takes these arguments; rendering arguments "
        "(`camera_id`, `camera_name`, `max_geom`, `visual_options`) pass through to Gymnasium's `MujocoEnv`.\n\n"
        f"{arguments_table(cls)}\n\n"
        f"`gymnasium.make(\"{bandit_id}\", **kwargs)` takes the arguments above (they go to the task) and these:\n\n"
        f"{arguments_table(BanditEnv)}\n"
    )
    if "## Arguments" not in body:
        raise ValueError(f"{cls.__name__}'s docstring has no '## Arguments' section")
    body = body.replace("## Arguments", arguments, 1)
    history = body.find("## Version History")
    if history < 0 or "\n## " in body[history + 3:]:
        raise ValueError(f"{cls.__name__}'s docstring must end with its '## Version History' section (the bandit's entry follows it)")
    return header + "\n" + body + "\n" + BANDIT_HISTORY + "\n"


def has_expert(name: str) -> bool:
    from smc_envs.experts import EXPERTS

    return f"SMC/{name}-v0" in EXPERTS


def render_picture(name: str, path: str) -> None:
    """Save a rendered frame of the task after a short seeded rollout."""
    import numpy as np
    from PIL import Image

    width, height = IMAGE_SIZE
    env = gym.make(f"SMC/{name}-v0", render_mode="rgb_array", width=width, height=height)
    env.reset(seed=0)
    env.action_space.seed(0)
    action = env.action_space.sample()
    for _ in range(12):
        env.step(action)
    Image.fromarray(np.asarray(env.render())).save(path)
    env.close()


def render_observation(name: str, path: str, scale: int = 4) -> None:
    """Save the default-size pixel observation after `reset(seed=0)`, enlarged `scale` times (nearest neighbour).

    A task with a retinal mapping (a `retina` argument) gets its plain and retinal views side by side.
    """
    import numpy as np
    from PIL import Image

    variants = [{}]
    if "retina" in inspect.signature(load_task_class(smc_envs.TASKS[name][0]).__init__).parameters:
        variants.append({"retina": True})
    views = []
    for kwargs in variants:
        env = gym.make(f"SMC/{name}-v0", obs_mode="pixels", **kwargs)
        obs, _ = env.reset(seed=0)
        env.close()
        views.append(np.asarray(obs))
    gap = np.full((views[0].shape[0], 2, 3), 255, dtype=np.uint8)
    image = np.concatenate([part for view in views for part in (view, gap)][:-1], axis=1)
    Image.fromarray(image.repeat(scale, axis=0).repeat(scale, axis=1)).save(path)


def render_expert_gif(name: str, path: str, size: tuple[int, int] = (240, 160), steps: int | None = None) -> None:
    """Save an animated GIF of the task's scripted expert (seed 0), one frame a control step.

    The episode runs `steps` steps (default: 36 or the task's episode length, whichever is more:
    the expert's trajectory, then the arm at rest) so the ball's flight falls on ordinary steps,
    not on the last step's fly-to-rest.
    """
    import numpy as np
    from PIL import Image

    from smc_envs.experts import EXPERTS

    env_id = f"SMC/{name}-v0"
    steps = max(36, gym.spec(env_id).max_episode_steps) if steps is None else steps
    expert = EXPERTS[env_id](gym.make(env_id, obs_mode="state").unwrapped)
    env = gym.make(env_id, obs_mode="state", render_mode="rgb_array", width=size[0], height=size[1], max_episode_steps=steps)
    _, info = env.reset(seed=0)
    actions, _ = expert.trajectory(info["task_state"], np.random.default_rng(0))
    frames = [env.render()]
    for step in range(steps):
        action = actions[step] if step < len(actions) else np.zeros(env.action_space.shape)
        _, _, terminated, truncated, _ = env.step(action)
        frames.append(env.render())
        if terminated or truncated:
            break
    env.close()
    images = [Image.fromarray(np.asarray(frame)).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for frame in frames]
    images += [images[-1]] * 10  # hold the end
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * 0.05), loop=0, optimize=True)


# Further pictures of a task's page: task -> ((file in docs/images, "module:function" that saves it to a path), ...).
EXTRA_PICTURES = {"Pour": (("pour_mugs.png", "smc_envs.pour:render_mug_splits"),)}


def render_extra_pictures(name: str) -> None:
    import importlib

    for filename, function in EXTRA_PICTURES.get(name, ()):
        module, _, attribute = function.partition(":")
        getattr(importlib.import_module(module), attribute)(os.path.join(DOCS_DIR, "images", filename))


def page_path(name: str) -> str:
    return os.path.join(ENV_DIR, f"{snake_case(name)}.md")


# Agent pages: module docstring (the method), constructor table, logger keys, measured figures.
GP_USAGE = """\
import gymnasium as gym
import smc_envs
from smc_agents import {name}

env = gym.make("SMC/ArmDynamics-v0")
agent = {name}(env, seed=0, verbose=1)
agent.learn(total_timesteps=300)         # 3 episodes; docs/benchmarks.md says how many it needs
agent.save("gp_mpc_arm")                 # gp_mpc_arm.npz: arrays + JSON, no pickle
agent = {name}.load("gp_mpc_arm", env=env)
action, _ = agent.predict(env.reset(seed=1)[0])
"""
DPPT_USAGE = """\
import gymnasium as gym
import smc_envs
from smc_agents import DeepPredictivePolicy

env = gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative")  # a 64x64 image in, one 20x7 trajectory out
# Small pretraining for this example (the defaults: 5,000 expert throws, 2,000 labeled images, 300 VAE epochs)
agent = DeepPredictivePolicy(env, seed=0, n_trajectories=100, n_labeled=50, vae_epochs=20, perception_epochs=2, data_dir="data")
agent.pretrain()                         # the expert data set (cached in data_dir), the trajectory VAE, the perception
agent.learn(total_timesteps=30)          # 30 trials of policy search over the 5-D latent action
agent.save("dppt_throw")                 # dppt_throw.pt: tensors + JSON, loads with torch.load(weights_only=True)
agent = DeepPredictivePolicy.load("dppt_throw", env=env)
trajectory, _ = agent.predict(env.reset(seed=1)[0], deterministic=True)  # (20, 7): the whole throw
"""
EM_USAGE = """\
import gymnasium as gym
import smc_envs
from smc_agents import EMGuidedRL

env = gym.make("SMC/ThrowBandit-v0", reward_mode="qualitative")  # a 64x64 image in, one 20x7 trajectory out
# Small pretraining for this example (the defaults: 5,000 expert throws, 2,000 labeled images, 300 VAE epochs)
agent = EMGuidedRL(env, seed=0, n_trajectories=100, n_labeled=50, vae_epochs=20, perception_epochs=2, m_steps=5, data_dir="data")
agent.learn(total_timesteps=20)          # pretraining, then 20 trials: an EM iteration (reward model, E-step, M-step) every 10
agent.save("em_throw")                   # em_throw.pt: tensors + JSON, loads with torch.load(weights_only=True)
agent = EMGuidedRL.load("em_throw", env=env)
trajectory, _ = agent.predict(env.reset(seed=1)[0], deterministic=True)  # the image policy alone: no task state at decision time
"""
# key -> (module, class, benchmark markers, usage code, what log_interval counts)
AGENTS = {
    "gp_mpc": ("smc_agents.gp_mpc", "GPMPC", ("bench-headline", "bench-gp-mpc-pace", "bench-gp-mpc-learning", "bench-gp-mpc-ball", "bench-gp-mpc-rrt", "bench-gp"),
               GP_USAGE.format(name="GPMPC"), "episodes"),
    "gp_q": ("smc_agents.gp_q", "GPQ", ("bench-gp-q-learning",), GP_USAGE.format(name="GPQ"), "episodes"),
    "dppt": ("smc_agents.dppt", "DeepPredictivePolicy", ("bench-dppt", "bench-experts"), DPPT_USAGE, "trials"),
    "em_grl": ("smc_agents.em_guided_rl", "EMGuidedRL", ("bench-em",), EM_USAGE, "trials"),
}
PAGE_NAMES = {"em_grl": "em_guided_rl"}  # zoo name -> page name, where they differ
AGENT_DIR = os.path.join(DOCS_DIR, "agents")
# Learned models that are not SB3-style agents: key -> (module, class, benchmark markers, usage code).
MODELS = {
    "visual_forward_model": ("smc_agents.visual_forward_model", "VisualForwardModel", ("bench-visual-forward-model",), """\
import gymnasium as gym
import numpy as np
import smc_envs
from smc_agents import VisualForwardModel

env = gym.make("SMC/GazeForwardModel-v0")      # 64x64 eye images, 10 gaze shifts an episode
model = VisualForwardModel(seed=0)
rng = np.random.default_rng(0)
image, _ = env.reset(seed=0)
for shift in range(10):                          # docs/benchmarks.md measures 200
    command = rng.uniform(-1, 1, size=2)
    after, *_ = env.step(command)
    model.observe(image, after, command)         # ORB matches -> (pixel, command) -> displacement samples
    image = after
flow = model.predict_flow([0.5, -0.2])           # (64, 64, 2): where every pixel goes for this gaze shift
command = model.saccade([40.0, 20.0])            # the gaze shift that brings pixel (40, 20) to the fovea
model.save("gaze_model")                         # gaze_model.npz: arrays + JSON, no pickle
model = VisualForwardModel.load("gaze_model")
"""),
}


def benchmark_link(marker: str) -> str:
    """A list item linking to the section of docs/benchmarks.md between the marker comments."""
    path = os.path.join(DOCS_DIR, "benchmarks.md")
    text = open(path).read() if os.path.exists(path) else ""
    start = f"<!-- {marker}:start -->"
    if start not in text:
        return f"- `{marker}`: not measured yet (run the benchmark script named in docs/benchmarks.md)"
    heading = next(line for line in text[text.index(start):].splitlines() if line.startswith("## "))
    title = heading[3:].strip()
    anchor = re.sub(r"[^a-z0-9 _-]", "", title.lower()).replace(" ", "-")
    return f"- [{title}](../benchmarks.md#{anchor})"


def agent_page(key: str) -> str:
    import importlib

    module_name, class_name, markers, usage, unit = AGENTS[key]
    module = importlib.import_module(module_name)
    cls = getattr(module, class_name)
    log_rows = "\n".join(f"| `{name}` | {meaning.replace('|', chr(92) + '|')} |" for name, meaning in module.LOG_KEYS.items())
    return "\n".join([
        f"# {class_name}",
        "",
        f"`from {module_name.rsplit('.', 1)[0]} import {class_name}` (also `smc-zoo train --algo {key}`)",
        "",
        "## Method",
        inspect.cleandoc(module.__doc__),
        "",
        "## Usage",
        "```python",
        usage.rstrip("\n"),
        "```",
        "",
        "## Parameters",
        arguments_table(cls),
        "",
        "## Log lines",
        f"Recorded with the SB3 logger (`verbose=1` prints them) at the end of every `log_interval` {unit}.",
        "",
        "| Key | Meaning |",
        "|---|---|",
        log_rows,
        "",
        "## Measured",
        "The measurements live in one place, [docs/benchmarks.md](../benchmarks.md), written by committed scripts:",
        "",
        *(benchmark_link(marker) for marker in markers),
        "",
    ])


def model_page(key: str) -> str:
    """The page of a learned model that is not an SB3-style agent: method, usage, parameters, measurements."""
    import importlib

    module_name, class_name, markers, usage = MODELS[key]
    cls = getattr(importlib.import_module(module_name), class_name)
    return "\n".join([
        f"# {class_name}", "",
        f"`from {module_name.rsplit('.', 1)[0]} import {class_name}`: a learned model, used through its methods (not an SB3-style agent).", "",
        "## Method", inspect.cleandoc(importlib.import_module(module_name).__doc__), "",
        "## Usage", "```python", usage.rstrip("\n"), "```", "",
        "## Parameters", arguments_table(cls), "",
        "## Measured",
        "The measurements live in one place, [docs/benchmarks.md](../benchmarks.md), written by committed scripts:", "",
        *(benchmark_link(marker) for marker in markers), "",
    ])


def agent_path(key: str) -> str:
    return os.path.join(AGENT_DIR, f"{PAGE_NAMES.get(key, key)}.md")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="only check that every page is current")
    args = parser.parse_args(argv)
    pages = [(page_path(name), env_page(name), name) for name in smc_envs.TASKS]
    pages += [(agent_path(key), agent_page(key), None) for key in AGENTS]
    pages += [(agent_path(key), model_page(key), None) for key in MODELS]
    stale = []
    for path, text, task in pages:
        if args.check:
            current = open(path).read() if os.path.exists(path) else None
            if current != text:
                stale.append(path)
            continue
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as handle:
            handle.write(text)
        if task is not None:  # env pages come with a rendered picture
            os.makedirs(os.path.join(DOCS_DIR, "images"), exist_ok=True)
            render_picture(task, os.path.join(DOCS_DIR, "images", f"{snake_case(task)}.png"))
            render_observation(task, os.path.join(DOCS_DIR, "images", f"{snake_case(task)}_observation.png"))
            if has_expert(task):
                render_expert_gif(task, os.path.join(DOCS_DIR, "images", f"{snake_case(task)}_expert.gif"))
            render_extra_pictures(task)
        print(f"wrote {path}")
    if stale:
        print("stale pages (run python docs/generate.py):", *stale, sep="\n  ")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
