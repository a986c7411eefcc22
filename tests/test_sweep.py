"""mavferry sweep: the grid, both engines agreeing, failures reported, resume, bad --set."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

from mavferry.cli import main
from mavferry.sweep import algos
from mavferry.sweep.algos import AlgoRef
from mavferry.sweep.grid import SweepError, build_tasks, parse_seeds, settings_for


def read_results(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``results.jsonl``."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


@pytest.fixture
def fake_algo(monkeypatch):
    """Register the test-only pseudo-algorithm (tests/sweep_fake.py) as "fake"."""
    monkeypatch.setitem(
        algos.ALGORITHMS, "fake", AlgoRef("sweep_fake:FakeConfig", "sweep_fake:train")
    )
    # Spawned pool workers get the driver's sys.path; Ray workers get PYTHONPATH.
    tests_dir = str(Path(__file__).resolve().parent)
    monkeypatch.setenv("PYTHONPATH", tests_dir)
    return "fake"


def by_id(rows):
    return {r["id"]: r for r in rows}


# ---- grid ------------------------------------------------------------------------
def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("5, 0,2-3") == [0, 2, 3, 5]
    for bad in ("", "a", "3-1", "1-", "-1"):
        with pytest.raises(SweepError):
            parse_seeds(bad)


def test_settings_are_typed_and_ids_stable(fake_algo, network1):
    from mavferry.sweep.grid import parse_set_options

    opts = parse_set_options(["planner=tsp,greedy", "scale=none,0.5", "episodes=3"])
    combos = settings_for("fake", opts)
    assert combos[0] == (("planner", "tsp"), ("scale", None), ("episodes", 3))
    assert len(combos) == 4
    specs = build_tasks([network1], ["fake"], [0, 1], ["scale=0.5", "episodes=3"])
    assert [s.task_id for s in specs] == [
        "network1.fake.scale=0.5_episodes=3.s0",
        "network1.fake.scale=0.5_episodes=3.s1",
    ]
    assert specs[0].setting == "scale=0.5 episodes=3"
    again = build_tasks([network1], ["fake"], [0, 1], ["scale=0.5", "episodes=3"])
    assert [s.key() for s in again] == [s.key() for s in specs]
    # The key holds the whole config, defaults included: changed defaults mean a new task.
    assert specs[1].key()["config"] == {
        "episodes": 3,
        "planner": "tsp",
        "scale": 0.5,
        "fail_seed": -1,
        "die_seed": -1,
        "seed": 1,
    }


def test_td0_config_fields_are_the_keys(network1):
    specs = build_tasks([network1], ["td0"], [0], ["alpha=0.1,0.3", "features=seed,position"])
    assert [s.setting for s in specs] == [
        "alpha=0.1 features=seed",
        "alpha=0.1 features=position",
        "alpha=0.3 features=seed",
        "alpha=0.3 features=position",
    ]


# ---- bad input: exit 2 with a clear message --------------------------------------
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "nosuch=1"], "--set nosuch: no such parameter"),
        (["--set", "episodes=ten"], "td0 needs episodes to be int"),
        (["--set", "episodes=1.5"], "td0 needs episodes to be int"),
        (["--set", "alpha=2"], "td0 rejects it"),
        (["--set", "features=fancy"], "features to be 'seed' | 'position'"),
        (["--set", "alpha"], "expected KEY=V1[,V2...]"),
        (["--set", "alpha=0.1,"], "empty value"),
        (["--set", "seed=1"], "seeds are swept with --seeds"),
        (["--set", "alpha=0.1", "--set", "alpha=0.2"], "given twice"),
        (["--seeds", "4-2"], "runs backwards"),
        (["--algos", "td0,sarsa"], "unknown algorithm 'sarsa'"),
        (["--engine", "spark"], "is not one of 'local', 'ray'"),
    ],
)
def test_bad_options_exit_2(args, message, missions_dir, tmp_path, capsys):
    code, _, err = run(
        [
            "sweep",
            str(missions_dir / "network1.toml"),
            "--algos",
            "td0",
            "--out",
            str(tmp_path),
            *args,
        ],
        capsys,
    )
    assert code == 2
    assert message in err
    assert "Traceback" not in err


def test_ray_missing_says_how_to_install(monkeypatch, missions_dir, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    code, _, err = run(
        [
            "sweep",
            str(missions_dir / "network1.toml"),
            "--algos",
            "td0",
            "--engine",
            "ray",
            "--out",
            str(tmp_path),
        ],
        capsys,
    )
    assert code == 2
    assert "pip install 'mavferry[ray]'" in err


# ---- running -----------------------------------------------------------------------
@pytest.mark.parametrize("reuse", [False, True], ids=["fresh-workers", "reused-workers"])
def test_failing_and_dying_tasks_are_reported_and_the_rest_finish(
    reuse, fake_algo, missions_dir, tmp_path, capsys
):
    out = tmp_path / "sw"
    code, stdout, err = run(
        [
            *("sweep", str(missions_dir / "network3.toml"), "--algos", "fake", "--seeds", "0-4"),
            *("--set", "fail_seed=1", "--set", "die_seed=3", "--workers", "2"),
            *("--out", str(out), "--json"),
            *(["--reuse-workers"] if reuse else []),
        ],
        capsys,
    )
    assert code == 1
    data = json.loads(stdout)
    assert data["tasks"] == 5 and data["failed"] == 2
    failed = {f["seed"]: f for f in data["failures"]}
    assert "RuntimeError: planted failure at seed 1" in failed[1]["error"]
    assert "worker process died" in failed[3]["error"]
    assert "2 times" in failed[3]["error"]  # re-run alone once, so the blame is certain
    assert failed[3]["params"] == {"fail_seed": 1, "die_seed": 3}
    assert "seed 1" in err and "seed 3" in err
    rows = read_results(out / "results.jsonl")
    assert [r["seed"] for r in rows] == [0, 1, 2, 3, 4]
    assert {r["seed"]: r["status"] for r in rows} == {
        0: "ok",
        1: "failed",
        2: "ok",
        3: "failed",
        4: "ok",
    }
    assert data["groups"][0]["seeds"] == 3 and data["groups"][0]["failed"] == 2


@pytest.mark.slow
def test_resume_skips_finished_tasks(fake_algo, missions_dir, tmp_path, capsys):
    out = tmp_path / "sw"
    base = ["sweep", str(missions_dir / "network4.toml"), "--algos", "fake", "--workers", "1"]
    base += ["--out", str(out), "--json", "--no-plot"]
    code, stdout, _ = run([*base, "--seeds", "0-1"], capsys)
    assert code == 0 and json.loads(stdout)["ran"] == 2
    first = {p.name: p.stat().st_mtime_ns for p in (out / "tasks").iterdir()}
    code, stdout, err = run([*base, "--seeds", "0-3"], capsys)
    data = json.loads(stdout)
    assert code == 0 and (data["ran"], data["skipped"]) == (2, 2)
    assert "resuming: 2 of 4" in err
    for name, mtime in first.items():
        assert (out / "tasks" / name).stat().st_mtime_ns == mtime  # not rewritten
    assert len(read_results(out / "results.jsonl")) == 4
    # A failed task is run again on resume; a changed parameter is a different task.
    code, stdout, _ = run([*base, "--seeds", "0-3", "--set", "planner=greedy"], capsys)
    assert json.loads(stdout)["ran"] == 4


@pytest.fixture
def ray_local():
    ray = pytest.importorskip("ray")
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_local_and_ray_engines_agree(missions_dir, tmp_path, capsys, ray_local):
    args = ["sweep", str(missions_dir / "network1.toml")]
    args += ["--algos", "td0,dqn", "--seeds", "0-1", "--json", "--no-plot"]
    # Tiny budgets; learning_starts and batch_size are dqn's only (td0 has no such fields).
    args += ["--set", "episodes=3", "--set", "learning_starts=200", "--set", "batch_size=32"]
    results = {}
    for engine in ("local", "ray"):
        out = tmp_path / engine
        code, stdout, _ = run(
            [*args, "--engine", engine, "--workers", "2", "--out", str(out)], capsys
        )
        assert code == 0, stdout
        results[engine] = by_id(read_results(out / "results.jsonl"))
        assert json.loads(stdout)["failed"] == 0
    assert results["local"].keys() == results["ray"].keys()
    assert len(results["local"]) == 4
    root = str(Path(__file__).resolve().parent.parent)
    for tid, loc in results["local"].items():
        ray_row = results["ray"][tid]
        assert (loc["engine"], ray_row["engine"]) == ("local", "ray")
        assert ray_row["route"] == loc["route"]
        assert ray_row["ad_s"] == loc["ad_s"]  # inf where 3 dqn episodes skip a node
        assert ray_row["ad_vs_best"] == loc["ad_vs_best"]
        assert loc["code"] == ray_row["code"] == root  # the workers ran this tree


@pytest.mark.slow
def test_a_ray_instance_of_its_own_leaves_no_folder_behind(missions_dir, tmp_path, capsys,
                                                         monkeypatch):  # fmt: skip
    """Without a running Ray, ``--engine ray`` starts one for the sweep; its sessions, logs
    and sockets (Ray's default: $TMPDIR/ray, left behind) go to a folder of its own, removed
    when the sweep ends: the temporary folder is as it was."""
    import tempfile

    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    temp = Path(tempfile.mkdtemp(prefix="mvf-"))  # short: Ray's socket paths live under it
    try:
        monkeypatch.setattr(tempfile, "tempdir", str(temp))
        monkeypatch.setenv("TMPDIR", str(temp))
        args = ["sweep", str(missions_dir / "network1.toml"), "--algos", "td0", "--seeds", "0",
                "--set", "episodes=3", "--json", "--no-plot", "--engine", "ray", "--workers",
                "1", "--out", str(tmp_path / "out")]  # fmt: skip
        code, stdout, _ = run(args, capsys)
        assert code == 0, stdout
        assert json.loads(stdout)["failed"] == 0 and not ray.is_initialized()
        assert sorted(p.name for p in temp.iterdir()) == []
    finally:
        shutil.rmtree(temp, ignore_errors=True)


def test_duplicate_scenarios_named_for_what_they_are(network1):
    """The same scenario twice and two different scenarios under one name are different
    mistakes, with different messages (they were swapped)."""
    with pytest.raises(SweepError, match="'network1' is given twice"):
        build_tasks([network1, network1], ["td0"], [0], [])
    other = dataclasses.replace(network1, uav=dataclasses.replace(network1.uav, speed_m_s=10.0))
    with pytest.raises(SweepError, match="name 'network1' is used by two different scenarios"):
        build_tasks([network1, other], ["td0"], [0], [])


def _strict_loads(text):
    def no_constant(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=no_constant)


def test_results_are_standard_json_and_incomplete_routes_stay_infinite(
    fake_algo, missions_dir, tmp_path, capsys
):
    """results.jsonl used to hold ``Infinity``; now null with ``"complete": false``, and the
    summary (fresh or resumed from disk) still counts that route's AD as infinite."""
    out = tmp_path / "sw"
    base = ["sweep", str(missions_dir / "network1.toml"), "--algos", "fake", "--workers", "1"]
    base += ["--set", "planner=partial", "--out", str(out), "--json", "--no-plot"]
    for seeds, ran, n in (("0", 1, 1), ("0-1", 1, 2)):  # the second run resumes seed 0
        code, stdout, _ = run([*base, "--seeds", seeds], capsys)
        assert code == 0 and json.loads(stdout)["ran"] == ran
        for line in (out / "results.jsonl").read_text().splitlines():
            row = _strict_loads(line)
            assert row["ad_s"] is None and row["complete"] is False
        for p in [*(out / "tasks").iterdir(), out / "summary.json", out / "baselines.json"]:
            _strict_loads(p.read_text())
        group = _strict_loads((out / "summary.json").read_text())["groups"][0]
        assert group["ad_s_mean"] is None and group["incomplete"] == group["seeds"] == n
        assert "| inf |" in (out / "summary.md").read_text()
