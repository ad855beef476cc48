"""The docs pages are current: regenerated from the code, they equal what is committed."""

import importlib.util
import os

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


@pytest.mark.parametrize("key", ["gp_mpc"])
def test_agent_page_is_current(key):
    generator = load_generator()
    path = generator.agent_path(key)
    assert os.path.exists(path), f"{path} missing: run python docs/generate.py"
    with open(path) as handle:
        assert handle.read() == generator.agent_page(key), f"{path} is stale: run python docs/generate.py"
    assert "| `horizon` |" in generator.agent_page(key)
