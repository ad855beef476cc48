"""The docs pages are current: regenerated from the code, they equal what is committed."""

import importlib.util
import os
import re

import pytest

import smc_envs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SECTIONS = ["## Description", "## Action Space", "## Observation Space", "## Rewards",
            "## Starting State", "## Episode End", "## Arguments", "## Version History"]


def load_generator():
    spec = importlib.util.spec_from_file_location("docs_generate", os.path.join(ROOT, "docs", "generate.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", list(smc_envs.TASKS))
def test_env_page_is_current(name):
    generator = load_generator()
    path = generator.page_path(name)
    assert os.path.exists(path), f"{path} missing: run python docs/generate.py"
    with open(path) as handle:
        assert handle.read() == generator.env_page(name), f"{path} is stale: run python docs/generate.py"


@pytest.mark.parametrize("name", list(smc_envs.TASKS))
def test_env_page_has_gymnasium_sections_and_picture(name):
    generator = load_generator()
    text = generator.env_page(name)
    positions = [text.find(section) for section in SECTIONS]
    assert all(p >= 0 for p in positions) and positions == sorted(positions)
    image = os.path.join(ROOT, "docs", "images", f"{generator.snake_case(name)}.png")
    assert os.path.getsize(image) > 1000


def test_every_argument_is_documented():
    generator = load_generator()
    for name, (entry_point, _) in smc_envs.TASKS.items():
        table = generator.arguments_table(smc_envs.bandit.load_task_class(entry_point))
        for row in table.splitlines()[2:]:
            assert not row.endswith("|  |"), f"{name}: undocumented argument in {row}"


@pytest.mark.parametrize("key,parameter", [("gp_mpc", "horizon"), ("gp_q", "omega"), ("dppt", "latent_dim"), ("em_grl", "kl_weight")])
def test_agent_page_is_current(key, parameter):
    generator = load_generator()
    path = generator.agent_path(key)
    assert os.path.exists(path), f"{path} missing: run python docs/generate.py"
    with open(path) as handle:
        assert handle.read() == generator.agent_page(key), f"{path} is stale: run python docs/generate.py"
    assert f"| `{parameter}` |" in generator.agent_page(key)


def python_blocks() -> list[tuple[str, int, str]]:
    """Every ```python block of README.md and docs/**/*.md: (file, index in file, code)."""
    paths = [os.path.join(ROOT, "README.md")]
    for folder, _, files in os.walk(os.path.join(ROOT, "docs")):
        paths += [os.path.join(folder, name) for name in sorted(files) if name.endswith(".md")]
    blocks = []
    for path in sorted(paths):
        with open(path) as handle:
            text = handle.read()
        for index, code in enumerate(re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)):
            blocks.append((os.path.relpath(path, ROOT), index, code))
    return blocks


def test_there_are_python_blocks_to_run():
    files = {path for path, _, _ in python_blocks()}
    assert {"README.md", os.path.join("docs", "agents", "gp_mpc.md")} <= files


@pytest.mark.parametrize("path,index,code", python_blocks(), ids=lambda value: str(value)[:40] if isinstance(value, str) else str(value))
def test_python_block_runs(path, index, code, tmp_path, monkeypatch, capsys):
    """Run the block as a script would, in a scratch folder (blocks may write files)."""
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"{path}[block {index}]", "exec"), {"__name__": "__main__"})


def test_model_pages_are_current():
    generator = load_generator()
    for key in generator.MODELS:
        path = generator.agent_path(key)
        assert os.path.exists(path), f"{path} missing: run python docs/generate.py"
        with open(path) as handle:
            assert handle.read() == generator.model_page(key), f"{path} is stale: run python docs/generate.py"
