"""Adding a learner is one module plus one registry line: a toy learner (tests/toy_learner.py)
and the line below, added at interpreter start, are all that train, train --from, sweep,
bench learners and run need."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mavferry.core.errors import MavferryError
from mavferry.learners import registry

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
LINE = (
    'LEARNERS["toy"] = Learner("toy", "toy_learner", "ToyConfig", "ToyAgent", ("toy.json",), '
    '"round robin behind the learner API (tests)")'
)


@pytest.fixture
def mavferry_with_toy(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    # sitecustomize runs in every interpreter started with this PYTHONPATH (workers too)
    (site / "sitecustomize.py").write_text(
        f"from mavferry.learners.registry import LEARNERS, Learner\n{LINE}\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(TESTS), str(ROOT)])}

    def run(*argv: str) -> dict:
        proc = subprocess.run(
            [sys.executable, "-m", "mavferry", *argv],
            capture_output=True, text=True, env=env, timeout=300, check=False, cwd=tmp_path,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-2000:]
        return json.loads(proc.stdout)

    return run


def test_the_registry_is_the_only_list_of_learners():
    assert registry.names() == tuple(registry.LEARNERS) == ("td0", "dqn")
    with pytest.raises(Exception, match="choose one of td0, dqn"):
        registry.get("toy")


@pytest.mark.slow
def test_a_new_learner_is_one_module_plus_one_line(mavferry_with_toy, tmp_path):
    run = mavferry_with_toy
    out = tmp_path / "toy"
    doc = run("train", "network1", "--algo", "toy", "--out", str(out), "--sim-laps", "10", "--json")
    assert doc["algo"] == "toy" and doc["route"] == ["A", "B", "C", "D"]
    assert (out / "toy.json").is_file() and (out / "route.json").is_file()
    assert run("train", "--from", str(out), "--sim-laps", "10", "--json")["route"] == doc["route"]
    sweep = tmp_path / "sweep"
    run("sweep", "network1", "--algos", "toy", "--seeds", "0-1", "--workers", "1",
        "--out", str(sweep), "--no-plot", "--json")  # fmt: skip
    rows = [json.loads(line) for line in (sweep / "results.jsonl").read_text().splitlines()]
    assert [r["algo"] for r in rows] == ["toy", "toy"] and rows[0]["status"] == "ok"
    bench = run("bench", "learners", "--algos", "toy", "--random", "", "--json")
    assert {r["algo"] for r in bench["results"]} == {"toy"} and len(bench["results"]) == 4
    rep = run("run", "network1", "--algo", "toy", "--out", str(tmp_path / "run"), "--json")
    assert rep["verdict"] == "PASS" and rep["train"]["algo"] == "toy"


def test_the_fleet_learner_registers_like_the_single_ferry_ones():
    fleet = registry.get_fleet("td0")
    assert fleet.config_cls().episodes >= 0 and callable(fleet.train)
    assert fleet.model_files == ()  # a fleet learner saves no model: never a load_agent match
    assert fleet not in registry.LEARNERS.values()
    with pytest.raises(MavferryError, match="a learner for K ferries is one of td0"):
        registry.get_fleet("dqn")
