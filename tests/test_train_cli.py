"""``mavferry train``: JSON output, --out files, --force, --from, exit codes."""

from __future__ import annotations

import json

import pytest

from mavferry.cli import main


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else int(code)), out.out, out.err


@pytest.mark.slow
def test_train_json_and_out_and_load(missions_dir, tmp_path, capsys):
    sc = str(missions_dir / "network1.toml")
    out_dir = tmp_path / "run"
    argv = ["train", sc, "--algo", "td0", "--episodes", "5", "--seed", "1", "--out", str(out_dir)]
    code, out, _ = run([*argv, "--json", "--sim-laps", "50"], capsys)
    assert code == 0
    doc = json.loads(out)
    for key in ("scenario", "algo", "seed", "route", "ad_s", "sim_ad_s", "train_s", "peak_rss_mb"):
        assert key in doc
    assert doc["scenario"] == "network1" and doc["algo"] == "td0" and doc["seed"] == 1
    assert doc["ad_s"] < 128.0  # better than round robin
    names = {p.name for p in out_dir.iterdir()}
    assert {"td0.npz", "route.json", "metrics.json", "learning_curve.png"} <= names
    route_doc = json.loads((out_dir / "route.json").read_text())
    assert route_doc["route"] == doc["route"] and route_doc["algo"] == "td0"
    assert route_doc["scenario"] == "network1" and route_doc["ad_s"] == pytest.approx(doc["ad_s"])
    metrics = json.loads((out_dir / "metrics.json").read_text())
    assert len(metrics["curve"]["returns"]) == 5
    # refuses to overwrite, then --force
    code, _, err = run([*argv, "--sim-laps", "50"], capsys)
    assert code == 2 and "already exists" in err and len(err.strip().splitlines()) == 1
    code, _, _ = run([*argv, "--sim-laps", "50", "--force", "--json"], capsys)
    assert code == 0
    # --from re-extracts the same route without SCENARIO
    code, out, _ = run(["train", "--from", str(out_dir), "--json", "--sim-laps", "50"], capsys)
    assert code == 0
    assert json.loads(out)["route"] == doc["route"]


@pytest.mark.slow
def test_same_seed_same_route_cli(missions_dir, capsys):
    sc = str(missions_dir / "network2.toml")
    argv = ["train", sc, "--episodes", "3", "--seed", "7", "--json", "--sim-laps", "20"]
    a = json.loads(run(argv, capsys)[1])
    b = json.loads(run(argv, capsys)[1])
    assert a["route"] == b["route"]


def test_table_output(capsys):
    code, out, _ = run(
        ["train", "network1", "--episodes", "2", "--sim-laps", "20", "--polish"], capsys
    )
    assert code == 0
    assert "best-cycle" in out and "td0+local-search" in out and "peak RSS" in out


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["train", "no/such/file.toml"], "no/such/file.toml"),
        (["train", "network1", "--algo", "ppo"], "--algo"),
        (["train", "network1", "--episodes", "0"], "--episodes"),
        (["train"], "SCENARIO"),
        (["train", "--from", "/nonexistent-dir"], "route.json"),
    ],
)
def test_bad_input_exits_2(argv, needle, capsys):
    code, _, err = run(argv, capsys)
    assert code == 2
    assert needle in err


def test_bad_scenario_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    code, _, err = run(["train", str(bad)], capsys)
    assert code == 2 and err.startswith("mavferry: error:")


@pytest.mark.slow
def test_train_dqn_cli_writes_state_dict(tmp_path, capsys):
    pytest.importorskip("torch")
    out_dir = tmp_path / "dqn"
    argv = ["train", "network1", "--algo", "dqn", "--episodes", "2", "--out", str(out_dir)]
    code, out, _ = run([*argv, "--json", "--sim-laps", "20"], capsys)
    assert code == 0
    doc = json.loads(out)
    assert doc["algo"] == "dqn" and doc["peak_rss_mb"] > 0
    assert (out_dir / "dqn.pt").is_file() and (out_dir / "route.json").is_file()
    code, out, _ = run(["train", "--from", str(out_dir), "--json", "--sim-laps", "20"], capsys)
    assert code == 0 and json.loads(out)["route"] == doc["route"]


def test_policy_missing_nodes_reported_not_crashing(capsys):
    pytest.importorskip("torch")
    # 1 episode is below dqn's learning_starts: an untrained net, which misses nodes
    code, out, _ = run(
        ["train", "network1", "--algo", "dqn", "--episodes", "1", "--sim-laps", "20"], capsys
    )
    assert code == 0
    assert "td0" not in out and "dqn" in out


def test_load_refuses_a_model_of_another_scenario(tmp_path, capsys):
    """network2 has network1's node count: the fingerprint, not the count, refuses it."""
    out_dir = tmp_path / "m"
    argv = ["train", "network1", "--episodes", "1", "--sim-laps", "20", "--out", str(out_dir)]
    assert run(argv, capsys)[0] == 0
    code, _, err = run(["train", "network2", "--from", str(out_dir), "--sim-laps", "20"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "trained on scenario 'network1'" in err and "'network2'" in err
