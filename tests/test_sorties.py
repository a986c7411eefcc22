"""Sorties (issue 16): split by the pack, chained, and the long-run AD with swaps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mavferry.core.route import Route
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.interpret import nav_sequence
from mavferry.mission.sorties import EnergyError, _Table, mission_energy_wh, plan_sorties
from mavferry.timing.flight import MulticopterFlight, scenario_flight

ROUTE = Route.parse("A,B,C,D,C,B")


@pytest.fixture(scope="module")
def quad(network1):
    """network1 flown by the SITL quad on a 5 Ah pack."""
    return dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=5000))


@pytest.mark.parametrize("kinematics", ["constant", "multicopter"])
def test_sorties_fit_the_pack_and_chain(quad, kinematics):
    plan = plan_sorties(quad, ROUTE, laps=5, flight=scenario_flight(quad, kinematics))
    m = len(plan.cycle)
    assert sum(s.visits for s in plan.sorties) == 5 * m
    assert len(plan.sorties) >= 2  # 5 laps ≈ 140 Wh: far beyond one 50.4 Wh sortie
    offset = 0
    for s in plan.sorties:
        assert s.start == offset
        assert s.energy_wh == pytest.approx(mission_energy_wh(s.compiled))
        assert s.energy_wh <= 50.4 + 1e-9 and s.reserve_pct_left >= 20.0 - 1e-9
        items = s.compiled.mission.items
        flown = [items[q].node_id for q in nav_sequence(s.compiled.mission) if items[q].node_id]
        expected = [plan.cycle.nodes[(offset + k) % m] for k in range(s.visits)]
        assert flown == expected  # starts where the last one stopped
        assert items[-1].command == 20  # MAV_CMD_NAV_RETURN_TO_LAUNCH
        offset = (offset + s.visits) % m
    assert plan.energy_wh == pytest.approx(sum(s.energy_wh for s in plan.sorties))


@pytest.mark.parametrize("hover_s", [0.0, 5.0])
def test_long_sorties_are_spliced_exactly(network1, hover_s):
    uav = dataclasses.replace(network1.uav, hover_s=hover_s)
    big = dataclasses.replace(network1, uav=uav, vehicle=VehicleProfile(battery_mah=40000))
    table = _Table(big, ROUTE, MulticopterFlight(big.vehicle), 2.0, 1000)
    for start in (0, 3):
        for visits in (13, 20, 31):
            spliced = table.figures(start, visits)
            direct = table._figures(start, visits)
            assert spliced[0] == pytest.approx(direct[0], rel=1e-9)
            assert spliced[2] == pytest.approx(direct[2], rel=1e-9)
            np.testing.assert_allclose(spliced[1], direct[1], rtol=1e-9)


def test_swaps_cost_delay_and_the_choice_is_the_least(quad):
    plan = plan_sorties(quad, ROUTE, laps=4, flight=scenario_flight(quad, "multicopter"))
    assert plan.ad_s > plan.ad_without_swaps_s
    assert plan.choices[0].ad_s == plan.ad_s
    assert all(plan.ad_s <= c.ad_s + 1e-9 for c in plan.choices)
    labels = [c.label for c in plan.choices]
    assert labels[0] == "least AD" and "greedy" in labels
    slower = dataclasses.replace(quad, vehicle=dataclasses.replace(quad.vehicle, swap_s=600))
    assert (
        plan_sorties(slower, ROUTE, laps=4, flight=scenario_flight(slower, "multicopter")).ad_s
        > plan.ad_s
    )


def _event_sim_ad(visit_times, nodes, rates, period, periods, rng):
    """Independent message-level simulation on a periodic visit schedule: Poisson messages,
    picked up at the first visit of the source at or after generation, delivered at the
    first later visit of the destination; messages from the second period to the third
    from last (all delivered within the horizon)."""
    times = np.concatenate([np.asarray(visit_times) + k * period for k in range(periods)])
    where = np.tile(np.asarray(nodes), periods)
    lo, hi = period, (periods - 3) * period
    delays, weights = [], []
    n = rates.shape[0]
    for i in range(n):
        ti = times[where == i]
        for j in range(n):
            lam = rates[i, j]
            if i == j or lam == 0:
                continue
            tj = times[where == j]
            gen = rng.uniform(lo, hi, rng.poisson(lam * (hi - lo)))
            pick = ti[np.searchsorted(ti, gen, side="left")]
            drop = tj[np.searchsorted(tj, pick, side="right")]
            delays.append(drop - gen)
            weights.append(len(gen))
    d = np.concatenate(delays)
    return float(d.mean()), float(d.std() / np.sqrt(len(d)))


@pytest.mark.parametrize("swap_s", [0.0, 120.0, 900.0])
def test_ad_with_swaps_matches_an_event_simulation(quad, swap_s):
    sc = dataclasses.replace(quad, vehicle=dataclasses.replace(quad.vehicle, swap_s=swap_s))
    plan = plan_sorties(sc, ROUTE, laps=3, flight=scenario_flight(sc, "multicopter"))
    legs = np.asarray(plan.pattern_legs_s)
    # the schedule from the sorties' own timelines: visit k completes at cumsum of legs
    visit_times = np.concatenate(([0.0], np.cumsum(legs)[:-1]))
    period = float(legs.sum())
    periods = max(40, int(200_000 / period))
    rng = np.random.default_rng(7)
    sim, se = _event_sim_ad(visit_times, plan.pattern_nodes, sc.rate_matrix, period, periods, rng)
    assert abs(sim - plan.ad_s) < 4 * se + 1e-3 * plan.ad_s, (sim, se, plan.ad_s)


def test_pattern_legs_come_from_the_sorties(quad):
    """The long cycle's swap leg = touchdown − last visit + swap_s + first visit of the next."""
    plan = plan_sorties(quad, ROUTE, laps=1, flight=scenario_flight(quad, "multicopter"))
    (start, visits), *_ = plan.pattern
    s = plan.sorties[0]
    assert (s.start, s.visits) == (start, visits) or len(plan.pattern) > 1
    if len(plan.pattern) == 1:
        swap_leg = plan.pattern_legs_s[visits - 1]
        expected = s.touchdown_s - s.visit_done_s[-1] + 120.0 + s.visit_done_s[0]
        assert swap_leg == pytest.approx(expected)
        # touchdown = RTL at home + ArduCopter's loiter and landing (52.5 s from 40 m, SITL)
        rtl = next(ev for ev in s.compiled.timeline().events if ev.command == 20)
        assert s.touchdown_s == pytest.approx(rtl.reached_s + 52.5)


def test_no_pack_or_too_small_a_pack_is_refused(network1):
    with pytest.raises(EnergyError, match="battery_mah"):
        plan_sorties(network1, ROUTE, laps=2, flight=scenario_flight(network1))
    tiny = dataclasses.replace(network1, vehicle=VehicleProfile(battery_mah=800))
    with pytest.raises(EnergyError, match="no sortie plan flies A,B,C,D,C,B: a sortie from B"):
        plan_sorties(tiny, ROUTE, laps=2, flight=scenario_flight(tiny))


def test_sortie_plans_of_the_seed_networks_fit_the_pack(seed_network):
    """Issue target: under 10 s on network1–4; here a loose functional bound, no timing."""
    sc = dataclasses.replace(seed_network, vehicle=VehicleProfile(battery_mah=10000))
    from mavferry.planners.baselines import best_cycle

    plan = plan_sorties(sc, best_cycle(sc), laps=3, flight=scenario_flight(sc, "multicopter"))
    assert all(s.energy_wh <= plan.usable_wh + 1e-9 for s in plan.sorties)
