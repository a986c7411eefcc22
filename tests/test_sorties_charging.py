"""Charging instead of swapping, and the base the sorties fly from (issue 16)."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
from test_sorties import _event_sim_ad

from mavferry.cli import main
from mavferry.core.io import MISSIONS_DIR
from mavferry.core.route import Route
from mavferry.core.scenario import ScenarioError, load_scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.items import mavlink
from mavferry.mission.sorties import plan_sorties
from mavferry.timing.flight import scenario_flight

ROUTE = Route.parse("A,B,C,D,C,B")


def _with(network1, **vehicle):
    return dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=5000, **vehicle))


def _plan(sc):
    return plan_sorties(sc, ROUTE, laps=3, flight=scenario_flight(sc, "multicopter"))


def test_charging_downtime_is_the_energy_put_back(network1):
    plan = _plan(_with(network1, charge_w=500.0))
    assert plan.charge_w == 500.0 and plan.downtime_words == "charging at 500 W"
    for s in plan.sorties:
        assert s.downtime_s == pytest.approx(s.energy_wh * 3600.0 / 500.0)  # ~254 s for 35 Wh
    swapped = _plan(_with(network1))
    assert all(s.downtime_s == 120.0 for s in swapped.sorties)
    assert plan.ad_s > swapped.ad_s  # ~254 s on the charger against a 120 s swap
    faster = _plan(_with(network1, charge_w=5000.0))
    assert faster.ad_s < swapped.ad_s  # 25 s charges


@pytest.mark.parametrize("charge_w", [150.0, 1000.0])
def test_ad_with_charging_matches_an_event_simulation(network1, charge_w):
    """The schedule built here from each sortie's own visit times, touchdown and energy
    (downtime = energy / charge_w), not from the referee's long cycle."""
    sc = _with(network1, charge_w=charge_w)
    plan = plan_sorties(sc, ROUTE, laps=4, flight=scenario_flight(sc, "multicopter"))
    k = len(plan.pattern)
    recurring = plan.sorties[:k]
    assert [(s.start, s.visits) for s in recurring] == list(plan.pattern)
    times, nodes, t = [], [], 0.0
    m = len(plan.cycle)
    for s in recurring:
        times += [t + d for d in s.visit_done_s]
        nodes += [sc.index(plan.cycle.nodes[(s.start + j) % m]) for j in range(s.visits)]
        t += s.touchdown_s + s.energy_wh * 3600.0 / charge_w
    times_a = np.asarray(times) - times[0]
    period = t
    rng = np.random.default_rng(11)
    periods = max(40, int(200_000 / period))
    sim, se = _event_sim_ad(times_a, nodes, sc.rate_matrix, period, periods, rng)
    assert abs(sim - plan.ad_s) < 4 * se + 1e-3 * plan.ad_s, (sim, se, plan.ad_s)


def _base_scenario(tmp_path, base: str, extra: str = ""):
    text = (MISSIONS_DIR / "network1.toml").read_text()
    path = tmp_path / "based.toml"
    path.write_text(text + f'\n[sorties]\nbase = "{base}"\n' + extra)
    return path


def test_a_base_is_where_every_sortie_takes_off_and_lands(tmp_path):
    path = _base_scenario(tmp_path, "C", "\n[vehicle]\nbattery_mah = 5000\ncharge_w = 500\n")
    sc = load_scenario(path)
    assert sc.base == "C"
    c = sc.nodes[sc.index("C")]
    plan = plan_sorties(sc, ROUTE, laps=3, flight=scenario_flight(sc, "multicopter"))
    assert plan.base == "C"
    for s in plan.sorties:
        items = s.compiled.mission.items
        assert (items[0].lat_deg, items[0].lon_deg) == (c.lat_deg, c.lon_deg)  # home = C
        takeoff = items[1]
        assert takeoff.command == mavlink.MAV_CMD_NAV_TAKEOFF
        assert (takeoff.lat_deg, takeoff.lon_deg) == (c.lat_deg, c.lon_deg)
        assert items[-1].command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH  # back to C
        rtl = s.compiled.timeline().events[-1]
        assert rtl.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
    # the base changes the plan: from A (home, a corner of the line) against C
    at_home = plan_sorties(dataclasses.replace(sc, base=None), ROUTE, laps=3,
                           flight=scenario_flight(sc, "multicopter"))  # fmt: skip
    a = sc.nodes[0]
    assert (at_home.sorties[0].compiled.mission.items[0].lat_deg, at_home.base) == (a.lat_deg, None)
    assert plan.ad_s != pytest.approx(at_home.ad_s, rel=1e-3)
    e_home = [s.energy_wh for s in at_home.sorties]
    e_base = [s.energy_wh for s in plan.sorties]
    assert e_base != pytest.approx(e_home, rel=1e-3)


@pytest.mark.parametrize(
    ("extra", "field", "says"),
    [
        ("\n[vehicle]\ncharge_w = 0\n", "vehicle.charge_w", ""),
        ("\n[vehicle]\ncharge_w = -5.0\n", "vehicle.charge_w", ""),
        ("\n[vehicle]\ncharge_w = 500\nswap_s = 60\n", "vehicle.charge_w", "both given"),
        ('\n[sorties]\nbase = "Z"\n', "sorties.base", "'Z' is not a node id (A, B, C, D)"),
        ("\n[sorties]\nbase = 3\n", "sorties.base", ""),
        ('\n[sorties]\nbse = "A"\n', "sorties.bse", "not a known key"),
    ],
)
def test_bad_charging_keys_are_one_line_naming_file_and_field(tmp_path, capsys, extra, field, says):
    path = tmp_path / "bad.toml"
    path.write_text((MISSIONS_DIR / "network1.toml").read_text() + extra)
    with pytest.raises(ScenarioError, match=f"^{path}: {field}") as exc:
        load_scenario(path)
    assert says in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(SystemExit) as cli:
        main(["evaluate", str(path), "--route", "A,B,C,D"])
    err = capsys.readouterr().err.strip().splitlines()
    assert cli.value.code == 2 and len(err) == 1 and f"{path}: {field}" in err[0], err


def test_the_charging_keys_parse(tmp_path):
    sc = load_scenario(_base_scenario(tmp_path, "B", "\n[vehicle]\ncharge_w = 250.5\n"))
    assert sc.vehicle.charge_w == 250.5 and sc.base == "B"
    assert tomllib.loads((MISSIONS_DIR / "network1.toml").read_text()).get("sorties") is None
    assert load_scenario(MISSIONS_DIR / "network1.toml").base is None
