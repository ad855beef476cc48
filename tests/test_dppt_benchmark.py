"""The DPPT benchmarks' search-seed spread: what is stored, and what the section says about it."""

import importlib.util
import json
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_dppt_throw():
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    spec = importlib.util.spec_from_file_location("dppt_throw", os.path.join(ROOT, "benchmarks", "dppt_throw.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(variant: str, seed: int, final: float, search_seed: int | None = None) -> dict:
    record = {"variant": variant, "seed": seed, "excellent": [0.0, final], "measured": "2026-12-24"}
    return record if search_seed is None else record | {"search_seed": search_seed}


def test_spread_is_stored_apart_and_replaces_only_its_own_runs(tmp_path):
    bench = load_dppt_throw()
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"seeds": [0, 1], "trials": 180, "runs": [run("dppt", 0, 0.8), run("dppt", 1, 0.6)]}))
    bench.store_spread(str(path), [run("dppt", 0, 0.2, 100), run("dppt", 1, 0.4, 100)])
    stored = bench.store_spread(str(path), [run("dppt", 0, 1.0, 100)])  # a rerun of one spread run replaces it
    assert [r["excellent"][-1] for r in stored["runs"]] == [0.8, 0.6]  # the main protocol's runs are untouched
    assert sorted((r["seed"], r["excellent"][-1]) for r in stored["spread"]) == [(0, 1.0), (1, 0.4)]


def test_spread_summaries_count_every_run_once():
    bench = load_dppt_throw()
    stored = {"runs": [run("dppt", 0, 0.8), run("dppt", 1, 0.6), run("rwr", 0, 0.1), run("ppo", 0, 0.3)],
              "spread": [run("dppt", 0, 0.2, 100), run("dppt", 0, 0.5, 101), run("dppt", 1, 0.9, 100), run("rwr", 0, 0.3, 100)]}
    summaries = bench.spread_summaries(stored, "excellent", goal=0.8)
    assert [s["variant"] for s in summaries] == ["dppt", "rwr"]  # ppo has no spread runs
    summary = summaries[0]
    assert summary["runs"] == 5 and summary["reached"] == 2
    assert summary["mean"] == pytest.approx(0.6)
    assert summary["low"] <= summary["mean"] <= summary["high"]
    assert summary["per_seed"] == pytest.approx({0: 0.5, 1: 0.75})
    assert summary["search_seeds"] == [100, 101] and (summary["min"], summary["max"]) == (0.2, 0.9)
    assert summaries[1]["runs"] == 2 and summaries[1]["mean"] == pytest.approx(0.2)
    assert summary["against_dppt"] is None  # rwr against dppt, run for run: 0.3 - 0.2 and 0.1 - 0.8
    assert summaries[1]["against_dppt"][0] == pytest.approx(-0.3) and summaries[1]["against_dppt"][3] == 2
    text = " ".join(bench.spread_paragraph(summaries, "benchmarks/dppt_throw.py", "excellent", 0.8))
    assert "`dppt` **60%**" in text and "2 of them at 80% or more" in text and "within 25 points" in text
    assert "up to 60 points" in text and "`rwr` **20%**" in text and "-30 points" in text
    assert bench.spread_summaries({"runs": stored["runs"]}, "excellent", 0.8) == []
    assert bench.spread_paragraph([], "x", "excellent", 0.8) == []
