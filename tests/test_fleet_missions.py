"""Fleet missions: altitudes, system ids and start times that realise the plan's phases;
flying them on stubs (validate --uavs K) with PASS, a failed vehicle, and bad mission sets."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from mavferry.cli import main
from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario
from mavferry.dtn.fleet import (
    FleetError,
    FleetPlan,
    fleet_ad,
    plan_legs_s,
    replay_fleet,
    simulate_fleet_ad,
)
from mavferry.mission.fleet import compile_fleet, planned_fleet_timeline
from mavferry.pipeline.fleet import load_fleet, validate_fleet
from mavferry.planners.fleet import lock_periods, locked, plan_from_text, shared_route
from mavferry.timing.flight import scenario_flight


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


@pytest.mark.parametrize(("route", "k"), [("A,B,C,D,C,B", 2), ("A,B,C,D", 3)])
def test_start_times_realise_the_phases(network1, route, k):
    plan = shared_route(network1, k, Route.parse(route))
    vehicles = compile_fleet(network1, plan, laps=40)
    assert [v.altitude_m for v in vehicles] == [40.0 + 10.0 * f for f in range(k)]
    assert [v.sysid for v in vehicles] == list(range(1, k + 1))
    assert min(v.start_s for v in vehicles) == 0.0
    ferries, nodes, times = planned_fleet_timeline(network1, vehicles)
    lap = plan.routes[0].lap_time_s(network1)
    # ferry f visits routes[f].nodes[0] (node A) at offsets_s[f] + a common constant (mod L)
    a = network1.index(plan.routes[0].nodes[0])
    shifts = []
    for f in range(k):
        # the first pass over A in the steady cycle (the take-off is at home = A, not a visit)
        t = times[(ferries == f) & (nodes == a)][1]
        shifts.append((t - plan.offsets_s[f]) % lap)
    assert np.ptp(np.unwrap(np.array(shifts) / lap * 2 * np.pi)) < 1e-6
    # independent check: the seeded replay of the planned missions is the fleet referee's AD
    start = max(times[ferries == f].min() for f in range(k))
    end = min(times[ferries == f].max() for f in range(k)) - 2 * lap
    rep = replay_fleet((ferries, nodes, times), network1.rate_matrix, start_s=start, end_s=end,
                       rng=np.random.default_rng(4))  # fmt: skip
    assert abs(rep.ad_s - fleet_ad(network1, plan).ad_s) < 2.5 * rep.ci95_s


def test_separation_and_bad_requests(network1):
    plan = shared_route(network1, 2, Route.parse("A,B,C,D"))
    assert [v.altitude_m for v in compile_fleet(network1, plan, separation_m=25.0)] == [40, 65]
    with pytest.raises(Exception, match="distinct altitudes"):
        compile_fleet(network1, plan, separation_m=0.0)


@pytest.mark.sitl
def test_compile_and_validate_fleet_on_stubs(missions_dir, tmp_path, capsys):
    net = str(missions_dir / "network1.toml")
    out = tmp_path / "fleet.waypoints"
    code, _, err = run(
        ["compile", net, "--uavs", "2", "--route", "A,B,C,D,C,B", "--laps", "20", "-o", str(out)],
        capsys,
    )
    assert code in (0, None), err
    manifest = json.loads((tmp_path / "plan.json").read_text())
    assert [v["mission"] for v in manifest["vehicles"]] == ["fleet-1.waypoints",
                                                            "fleet-2.waypoints"]  # fmt: skip
    assert manifest["routes"] == [list("ABCDCB")] * 2 and len(manifest["offsets_s"]) == 2
    # paced (1000x) rather than as fast as possible: two free-running stubs on a loaded
    # 2-core machine are read in turn, and this test is about the plan, not the pace
    # plan.json is the one manifest: validate --plan flies a mission set as it flies sorties
    code, out_json, err = run(
        ["validate", net, "--plan", str(tmp_path / "plan.json"), "--speedup", "1000", "--json"],
        capsys,
    )  # fmt: skip
    assert code in (0, None), err + out_json
    doc = json.loads(out_json)
    assert doc["verdict"] == "PASS" and abs(doc["gap"]) < 0.02
    assert [v["flown_visits"] for v in doc["vehicles"]] == [120, 120]
    assert doc["planned_ad_s"] == pytest.approx(65.28, rel=0.03)
    # a manifest of an older mavferry (NAME.fleet.json) is still read
    (tmp_path / "fleet.fleet.json").write_text((tmp_path / "plan.json").read_text())
    sc = load_scenario(net)
    old = load_fleet(tmp_path / "fleet.fleet.json", sc, 2)
    assert [s.where for s in old] == [str(tmp_path / f"fleet-{k}.waypoints") for k in (1, 2)]


@pytest.mark.sitl
def test_a_failed_vehicle_is_named_and_the_other_reported(network1, tmp_path, capsys):
    code, _, err = run(
        ["compile", network1.source, "--uavs", "2", "--route", "A,B,C,D,C,B", "--laps", "10",
         "-o", str(tmp_path / "m.plan")],
        capsys,
    )  # fmt: skip
    assert code in (0, None), err
    assert (tmp_path / "m-2.plan").is_file()
    specs = load_fleet(tmp_path / "plan.json", network1, 2)
    # vehicle 2's autopilot answers with another system id: its flight is refused
    res = validate_fleet(network1, specs, stub_args={2: ("--sysid", "9")})
    assert res.failed == [2] and not res.passed
    assert res.verdict == "FAIL (vehicle 2 failed)"
    assert "system 9, not 2" in res.vehicles[1].error
    assert res.vehicles[0].flown_visits == res.vehicles[0].planned_visits == 60


def bad_set(missions_dir, tmp_path, capsys, edit, uavs="2"):
    net = str(missions_dir / "network1.toml")
    out = tmp_path / "set.waypoints"
    code, _, err = run(
        ["compile", net, "--uavs", "2", "--route", "A,B;B,C,D,C", "--laps", "5", "-o", str(out)],
        capsys,
    )
    assert code in (0, None), err
    manifest = tmp_path / "plan.json"
    data = json.loads(manifest.read_text())
    edit(data)
    manifest.write_text(json.dumps(data))
    return run(["validate", net, str(manifest), "--uavs", uavs], capsys)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["vehicles"][1].update(sysid=1), "vehicles[1].sysid = 1 is also vehicles[0]"),
        (lambda d: d["vehicles"][1].update(mission="set-1.waypoints"), "never visit C, D"),
        (lambda d: d["vehicles"][0].update(start_s=-3), "start_s = -3 must be a number >= 0"),
        (lambda d: d["vehicles"][0].update(mission="../x.waypoints"), "must be a file name"),
        (lambda d: d.update(vehicles=d["vehicles"][:1]), "lists 1 vehicles, --uavs is 2"),
        (lambda d: d.update(vehicles=None), "vehicles is missing or not a list"),
    ],
)
def test_bad_mission_sets(missions_dir, tmp_path, capsys, edit, message):
    code, out, err = bad_set(missions_dir, tmp_path, capsys, edit)
    assert code == 2, err
    assert message in err and len(err.strip().splitlines()) == 1 and not out


@pytest.mark.parametrize("offset", [20.0, 30.0])
def test_start_times_realise_hand_over_phases(network1, offset):
    # Two routes whose laps are commensurate (41.2 s and 82.5 s on network1): the AD
    # depends on when ferry 2 reaches the exchange node B (77.4 s at 20 s, 82.6 s at
    # 30 s); the compiled missions' planned replay must show the plan's figure.
    plan = FleetPlan((Route.parse("A,B"), Route.parse("B,C,D,C")), (0.0, offset))
    vehicles = compile_fleet(network1, plan, duration_s=20_000)
    ferries, nodes, times = planned_fleet_timeline(network1, vehicles)
    lap = max(v.compiled.lap_time_s for v in vehicles)
    start = max(times[ferries == f].min() for f in range(2)) + lap
    end = min(times[ferries == f].max() for f in range(2)) - 2 * lap
    rep = replay_fleet((ferries, nodes, times), network1.rate_matrix, start_s=start, end_s=end,
                       rng=np.random.default_rng(1))  # fmt: skip
    want = fleet_ad(network1, plan).ad_s
    assert abs(rep.ad_s - want) < 2.5 * rep.ci95_s, (rep, want)
    assert rep.ci95_s < 0.02 * want


def test_fleet_output_names(missions_dir, tmp_path, capsys):
    net = str(missions_dir / "network1.toml")
    code, out, err = run(
        ["compile", net, "--uavs", "2", "--route", "A,B,C,D", "--laps", "5", "-o",
         str(tmp_path / "f.waypoints"), "--json"],
        capsys,
    )  # fmt: skip
    assert code in (0, None), err
    assert json.loads(out)["output"] == str(tmp_path / "plan.json")
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "f-1.waypoints", "f-2.waypoints", "plan.json"
    ]  # fmt: skip
    code, _, err = run(
        ["compile", net, "--uavs", "2", "--route", "A,B,C,D", "-o", str(tmp_path / "f.waypoints")],
        capsys,
    )
    assert code == 2 and "already exists" in err
    code, _, err = run(["validate", net, str(tmp_path / "f-1.waypoints"), "--uavs", "2"], capsys)
    assert code == 2 and "takes the plan.json manifest" in err


@pytest.mark.sitl
def test_multicopter_fleet_compiles_and_flies_on_its_own_timing(missions_dir, tmp_path, capsys):
    """compile --uavs 2 --kinematics multicopter: starts and laps under the multicopter
    law; validate (kinematics from the manifest) flies both stubs on it and PASSes, with a
    figure per vehicle."""
    net = str(missions_dir / "network1.toml")
    out = tmp_path / "mc.waypoints"
    code, _, err = run(
        ["compile", net, "--uavs", "2", "--route", "A,B,C,D,C,B", "--laps", "8",
         "--kinematics", "multicopter", "-o", str(out), "--json"],
        capsys,
    )  # fmt: skip
    assert code in (0, None), err
    manifest = json.loads((tmp_path / "plan.json").read_text())
    assert manifest["kinematics"] == "multicopter"
    laps = [v["lap_time_s"] for v in manifest["vehicles"]]
    assert laps[0] == pytest.approx(laps[1]) and laps[0] > 250  # constant: 123.7 s
    # half a lap apart on the cycle; vehicle 2 climbs 10 m higher first (4 s at 2.5 m/s)
    starts = [v["start_s"] for v in manifest["vehicles"]]
    assert starts[0] - starts[1] == pytest.approx(laps[0] / 2 + 10 / 2.5, abs=0.05)
    code, out_json, err = run(
        ["validate", net, str(tmp_path / "plan.json"), "--uavs", "2", "--json"], capsys
    )
    assert code in (0, None), err
    doc = json.loads(out_json)
    assert doc["kinematics"] == "multicopter" and doc["verdict"] == "PASS"
    assert abs(doc["gap"]) < 0.005
    for v in doc["vehicles"]:
        assert v["kinematics"] == "multicopter" and v["planned_delivered"] > 0
        assert abs(v["gap"]) < 0.01 and abs(v["lap_gap"]) < 0.005


@pytest.mark.sitl
def test_a_vehicle_that_fails_mid_flight_is_named(network1, tmp_path, capsys):
    """Vehicle 2's pack runs out mid-mission (the stub crashes it): vehicle 1's flight is
    still reported whole, the verdict names vehicle 2."""
    code, _, err = run(
        ["compile", network1.source, "--uavs", "2", "--route", "A,B,C,D,C,B", "--laps", "10",
         "-o", str(tmp_path / "m.waypoints")],
        capsys,
    )  # fmt: skip
    assert code in (0, None), err
    specs = load_fleet(tmp_path / "plan.json", network1, 2)
    res = validate_fleet(network1, specs, stub_args={2: ("--battery-mah", "1500")})
    assert res.failed == [2] and res.verdict == "FAIL (vehicle 2 failed)"
    v1, v2 = res.vehicles
    assert v1.flown_visits == v1.planned_visits == 60 and not v1.error
    assert 0 < v2.flown_visits < v2.planned_visits and "of 60 cycle waypoints" in v2.error
    assert math.isfinite(res.flown.ad_s) and math.isfinite(v1.flown_ad_s)
    assert any("only what the vehicles that flew" in n for n in res.notes)


@pytest.mark.sitl
def test_two_autopilots_with_one_system_id_are_refused(network1, tmp_path, capsys, start_stub):
    code, _, err = run(
        ["compile", network1.source, "--uavs", "2", "--route", "A,B,C,D,C,B", "--laps", "5",
         "-o", str(tmp_path / "m.waypoints")],
        capsys,
    )  # fmt: skip
    assert code in (0, None), err
    a, b = start_stub(), start_stub()  # both answer as system 1
    manifest = str(tmp_path / "plan.json")
    code, out, err = run(
        ["validate", network1.source, manifest, "--uavs", "2", "--connect", f"{a.url};{b.url}"],
        capsys,
    )
    assert code == 2 and not out, err
    assert len(err.strip().splitlines()) == 1
    assert "answer as the same system 1" in err and "SYSID_THISMAV" in err
    code, _, err = run(
        ["validate", network1.source, manifest, "--uavs", "2", "--connect", a.url], capsys
    )
    assert code == 2 and "needs 2 autopilots separated by ';'" in err
    # two autopilots given, each with its own system id: their parameters are read (the
    # path of K ArduCopters) and both fly the plan
    home = (network1.home_lat_deg, network1.home_lon_deg, 0.0)
    one, two = (start_stub(home=home, extra_args=("--sysid", str(k))) for k in (1, 2))
    code, out, err = run(
        ["validate", network1.source, manifest, "--connect", f"{one.url};{two.url}",
         "--kinematics", "constant", "--json"],  # the stubs fly constant velocity
        capsys,
    )  # fmt: skip
    doc = json.loads(out)
    assert code in (0, None) and doc["verdict"] == "PASS", out
    urls = [v["autopilot"].rsplit(" at ", 1)[-1] for v in doc["vehicles"]]
    assert urls == [one.url, two.url] and doc["kinematics"] == "constant"


# ---- hand-over plans: laps locked to one period, phases chosen (issue 17, item 4) ----


def _n1_10ms(network1):
    return dataclasses.replace(network1, uav=dataclasses.replace(network1.uav, speed_m_s=10.0))


def test_locked_hand_over_plan_is_periodic_and_its_missions_fly_its_phase(network1):
    """Under multicopter the shuttle A,B laps 90.2 s and B,C,D,C 173.9 s: not 2:1, so the
    hand-over at B drifts through every phase. Locked, B,C,D,C is slowed to lap exactly
    twice the shuttle; the schedule is periodic (the referee exact over one period, and
    the event simulation agrees), the phase is chosen, and the compiled missions' planned
    replay is the referee's figure."""
    sc = _n1_10ms(network1)
    kin = "multicopter"
    given = plan_from_text(sc, 2, "A,B;B,C,D,C", flight=scenario_flight(sc, kin))
    free = fleet_ad(sc, given, flight=scenario_flight(sc, kin))
    assert not free.periodic
    plan = locked(sc, given, flight=scenario_flight(sc, kin))
    assert plan.strategy == "given locked" and plan.speeds_m_s[0] == 10.0
    assert 0.9 < plan.speeds_m_s[1] / 10.0 < 0.97
    laps = [float(x.sum()) for x in plan_legs_s(sc, plan, scenario_flight(sc, kin))]
    assert laps[1] == pytest.approx(2 * laps[0], rel=1e-9)
    ref = fleet_ad(sc, plan, flight=scenario_flight(sc, kin))
    assert ref.periodic and ref.ad_s < free.ad_s  # the chosen phase beats the drift's average
    sim = simulate_fleet_ad(sc, plan, laps=300, seed=3, flight=scenario_flight(sc, kin))
    assert abs(sim.ad_s - ref.ad_s) < 2.5 * sim.ci95_s
    vehicles = compile_fleet(sc, plan, duration_s=30_000, flight=scenario_flight(sc, kin))
    assert [v.speed_m_s for v in vehicles] == list(plan.speeds_m_s)
    ferries, nodes, times = planned_fleet_timeline(sc, vehicles)
    start = max(times[ferries == f].min() for f in range(2)) + laps[1]
    end = min(times[ferries == f].max() for f in range(2)) - 2 * laps[1]
    rep = replay_fleet((ferries, nodes, times), sc.rate_matrix, start_s=start, end_s=end,
                       rng=np.random.default_rng(2))  # fmt: skip
    assert abs(rep.ad_s - ref.ad_s) < 2.5 * rep.ci95_s, (rep, ref.ad_s)


def test_laps_that_cannot_lock_within_the_slowdown_are_refused(network1):
    sc = _n1_10ms(network1)
    plan = plan_from_text(sc, 2, "A,B;B,C,D,C", flight=scenario_flight(sc, "multicopter"))
    with pytest.raises(FleetError, match="cannot be slowed"):
        lock_periods(sc, plan, flight=scenario_flight(sc, "multicopter"), max_slowdown=0.01)


@pytest.mark.sitl
def test_hand_over_plan_on_stubs_multicopter_passes_constant_drifts(missions_dir, tmp_path,
                                                                    capsys):  # fmt: skip
    """The two-route plan that FAILs under constant timing (its ideal node-to-node laps
    are 0.4 s per reversal longer than any vehicle flies: the phase at B drifts) PASSes
    locked under multicopter, whose law includes the waypoint radius."""
    sc = _10ms_file(missions_dir, tmp_path)
    for kin, passes in (("multicopter", True), ("constant", False)):
        (tmp_path / kin).mkdir()
        out = tmp_path / kin / f"{kin}.waypoints"
        code, _, err = run(
            ["compile", sc, "--uavs", "2", "--route", "A,B;B,C,D,C", "--duration-s", "4000",
             "--kinematics", kin, "-o", str(out)],
            capsys,
        )  # fmt: skip
        assert code in (0, None), err
        code, out_json, err = run(
            ["validate", sc, str(tmp_path / kin / "plan.json"), "--uavs", "2", "--json"],
            capsys,
        )
        doc = json.loads(out_json)
        assert doc["kinematics"] == kin
        if passes:
            assert code in (0, None) and doc["verdict"] == "PASS" and abs(doc["gap"]) < 0.005
        else:
            assert code == 1 and doc["verdict"] == "FAIL" and abs(doc["gap"]) > 0.02, doc
            assert any("drifts" in n for n in doc["notes"]), doc["notes"]


def _10ms_file(missions_dir, tmp_path):
    text = (missions_dir / "network1.toml").read_text()
    lines = ["speed_m_s = 10.0" if ln.startswith("speed_m_s") else ln for ln in text.splitlines()]
    path = tmp_path / "network1-10ms.toml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_an_autopilot_that_closes_its_tcp_connection_is_one_line(capfd):
    """A TCP autopilot that goes away (a SITL killed mid-flight): pymavlink alone prints
    'EOF on TCP socket' to stdout on every read and carries on; the link fails at once
    with one line instead (the fleet names that vehicle)."""
    import socket
    import threading

    from mavferry.core.errors import MavferryError
    from mavferry.link.driver import VehicleLink

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)

    def accept_and_close() -> None:
        conn, _ = server.accept()
        conn.close()

    t = threading.Thread(target=accept_and_close, daemon=True)
    t.start()
    try:
        with pytest.raises(MavferryError, match="closed the connection") as exc:
            VehicleLink.connect(f"tcp:127.0.0.1:{server.getsockname()[1]}", timeout=5)
        assert exc.value.exit_code == 1
    finally:
        t.join(timeout=5)
        server.close()
    assert "EOF on TCP socket" not in capfd.readouterr().out


def test_lock_slows_from_the_speed_flown_not_the_one_commanded(network1):
    """network1 commands 20 m/s; a default quad flies 10.05 (ANGLE_MAX 30°). Slowing the
    command from 20 to 17 would change nothing under multicopter: the lock measures from
    the cap, and the route it does not slow keeps the scenario's command."""
    kin = "multicopter"
    mc = scenario_flight(network1, kin)
    plan = locked(network1, plan_from_text(network1, 2, "A,B;B,C,D,C", flight=mc), flight=mc)
    cap = network1.vehicle.cap_m_s
    assert plan.speeds_m_s[0] == 20.0 and 0.85 * cap < plan.speeds_m_s[1] < cap
    laps = [float(x.sum()) for x in plan_legs_s(network1, plan, scenario_flight(network1, kin))]
    assert laps[1] == pytest.approx(2 * laps[0], rel=1e-9)


def test_a_fleet_the_pack_cannot_fly_is_refused(missions_dir, tmp_path, capsys):
    """Review finding: compile --uavs checks each vehicle's mission on the declared pack
    (nothing written), honours --fence, and validate refuses a set before take-off."""
    quad, net = str(missions_dir / "network1-quad.toml"), str(missions_dir / "network1.toml")
    big = ["--uavs", "2", "--kinematics", "multicopter", "--laps", "3"]
    code, out, err = run(["compile", quad, *big, "-o", str(tmp_path / "f.waypoints")], capsys)
    assert code == 2 and not out and len(err.strip().splitlines()) == 1, err
    assert "f-1.waypoints: the mission needs" in err and "run --uavs 2" in err
    assert not list(tmp_path.iterdir())
    code, _, err = run(["compile", net, *big, "-o", str(tmp_path / "f.waypoints")], capsys)
    assert code in (0, None), err
    code, out, err = run(["validate", quad, "--plan", str(tmp_path / "plan.json")], capsys)
    assert code == 2 and not out and len(err.strip().splitlines()) == 1, err
    assert "f-1.waypoints: the mission needs" in err and "refused before take-off" in err
    code, _, err = run(
        ["compile", net, "--uavs", "2", "-o", str(tmp_path / "g.waypoints"), "--fence",
         str(tmp_path / "z.waypoints"), "--force"], capsys,
    )  # fmt: skip
    assert code == 2 and "--fence: scenario 'network1' declares no zone" in err
    air = str(missions_dir / "airspace1.toml")
    fence = tmp_path / "a" / "z.waypoints"
    fence.parent.mkdir()
    code, _, err = run(
        ["compile", air, "--uavs", "2", "--laps", "2", "-o", str(fence.parent / "a.waypoints"),
         "--fence", str(fence)], capsys,
    )  # fmt: skip
    assert code in (0, None), err
    assert fence.read_text().startswith("QGC WPL 110")


def test_validate_plan_reads_the_manifest_itself(missions_dir, tmp_path, capsys):
    """Review finding: --plan's read and parse errors name the file; a file that is no
    plan manifest is refused, not flown as one mission."""
    net = str(missions_dir / "network1.toml")
    code, _, err = run(
        ["compile", net, "--uavs", "2", "--laps", "2", "-o", str(tmp_path / "f.waypoints")],
        capsys,
    )
    assert code in (0, None), err
    bad = tmp_path / "bad" / "plan.json"
    bad.parent.mkdir()
    bad.write_text((tmp_path / "plan.json").read_text()[:40])
    empty = tmp_path / "e" / "plan.json"
    empty.parent.mkdir()
    empty.write_text("{}")
    for path, message in [
        (tmp_path / "nope" / "plan.json", "nope/plan.json: no such plan manifest file"),
        (bad, "bad/plan.json:3: invalid JSON"),
        (tmp_path / "f-1.waypoints", "f-1.waypoints: not a plan manifest"),
        (empty, "e/plan.json: vehicles is missing or empty, not a plan manifest"),
    ]:
        code, out, err = run(["validate", net, "--plan", str(path)], capsys)
        assert code == 2 and not out and len(err.strip().splitlines()) == 1, err
        assert message in err, err
