"""Issue 27 item 6: one figure per thing on a screen, the same start times in every view,
and ``validate SCEN plan.json`` without ``--uavs``."""

from __future__ import annotations

import json

import pytest

from mavferry.cli import main
from mavferry.pipeline.plots import vehicle_times


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return (0 if exc.value.code is None else int(exc.value.code)), out.out, out.err


@pytest.mark.sitl
def test_fleet_manifest_is_recognised_and_starts_agree(tmp_path, capsys):
    out = tmp_path / "n1.waypoints"
    code, stdout, err = run(["compile", "network1", "--uavs", "2", "--laps", "3", "-o", str(out),
                             "--json"], capsys)  # fmt: skip
    assert code == 0, err
    manifest = json.loads((tmp_path / "plan.json").read_text())
    starts = [v["start_s"] for v in manifest["vehicles"]]
    # the map's legend says the start the compile table and the manifest say, per vehicle
    labels = vehicle_times(manifest["offsets_s"], starts)
    assert labels == [f"start +{s:.1f} s" for s in starts] and min(starts) == 0.0
    assert vehicle_times([0.0, 61.8], None) == ["phase 0.0 s", "phase 61.8 s"]
    code, stdout, err = run(["validate", "network1", str(tmp_path / "plan.json"), "--json"],
                            capsys)  # fmt: skip
    assert code == 0, err
    assert "cannot tell the format" not in err
    doc = json.loads(stdout)
    assert len(doc["vehicles"]) == 2 and doc["verdict"] == "PASS"


def test_two_lower_bounds_are_labelled_apart(capsys):
    code, out, _ = run(["baselines", "network1", "--sim-laps", "10"], capsys)
    assert code == 0 and "direct-flight lower bound LB 33.68 s" in out
    code, out, _ = run(["baselines", "network1", "--uavs", "2", "--sim-laps", "10"], capsys)
    assert code == 0 and "LB_K" in out and "lower bound 33.68" not in out


@pytest.mark.sitl
@pytest.mark.slow
def test_fleet_report_opens_with_what_each_vehicle_flies(tmp_path, capsys):
    out = tmp_path / "f"
    code, stdout, err = run(["run", "network1", "--uavs", "2", "--episodes", "10", "--laps", "3",
                             "--out", str(out), "--json"], capsys)  # fmt: skip
    assert code == 0, err
    fl = json.loads(stdout)["fleet"]
    md = (out / "report.md").read_text()
    top = md.split("## Learned route")[0]
    assert f"**Fleet average delay (AD): {fl['ad_s']:.1f} s**" in top
    starts = sorted((v["start_s"], v["vehicle"]) for v in fl["flights"]["vehicles"])
    rows = [ln for ln in top.splitlines() if ln.startswith("| +")]
    assert [r.split("|")[1].strip() for r in rows] == [f"+{s:.1f} s" for s, _ in starts]
    assert all(f"`mission-{v}.waypoints`" in rows[k] for k, (_, v) in enumerate(starts))
    assert "energy not planned" in top and "**LB_K**" in md
