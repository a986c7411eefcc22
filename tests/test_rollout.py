"""Issue 26: the rollout controller on the oracle cycle, generated on/off families, and
``bench adaptive --family`` (table and JSON)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from mavferry.cli import main
from mavferry.dtn.family import family, member, two_villages
from mavferry.dtn.online import Knowledge, OnlineSim, run
from mavferry.learners.online import RolloutParams
from mavferry.pipeline.adaptive_family import bench_family
from mavferry.planners.online import (
    RolloutController,
    fixed_controller,
    oracle_cycle,
    rollout_controller,
    rollout_costs,
)


def _expected_cost_by_steps(seq, times, waiting, aboard, rates, horizon, dt=0.05, rate_at=None):
    """Independent reference for rollout_costs: step the *expected* buffers of every node
    and the cargo through time (explicit Euler on the fluid model), integrating the number
    of undelivered messages; a visit moves a node's buffer aboard and delivers its cargo."""
    n = rates.shape[0]
    buf = waiting.astype(float).copy()  # expected messages at i for j
    ride = np.zeros((n, n))  # aboard, by (source, destination)
    cargo = aboard.astype(float).copy()  # aboard for j, of unknown source
    total, t, k = 0.0, 0.0, 0
    while t < horizon - 1e-12:
        nxt = min(times[k] if k < len(times) else horizon, horizon)
        while t < nxt - 1e-12:
            h = min(dt, nxt - t)
            lam = rates if rate_at is None else rate_at(t + h / 2)
            n_now = buf.sum() + ride.sum() + cargo.sum()
            total += h * (n_now + lam.sum() * h / 2)
            buf += lam * h
            t += h
        if k < len(times) and times[k] < horizon:
            i = seq[k]
            cargo[i] = 0.0
            ride[:, i] = 0.0
            ride[i] += buf[i]
            buf[i] = 0.0
        k += 1
    return total


def test_rollout_costs_match_an_independent_fluid_integration():
    rng = np.random.default_rng(3)
    n = 5
    rates = rng.uniform(0.0, 0.2, size=(n, n))
    np.fill_diagonal(rates, 0.0)
    waiting = rng.integers(0, 6, size=(n, n)).astype(float)
    np.fill_diagonal(waiting, 0.0)
    waiting[0] = 0.0  # the ferry has just picked up at node 0
    aboard = rng.integers(0, 5, size=n).astype(float)
    seqs = np.array([[1, 2, 3, 4, 0, 1, 2, 3, 4, 0], [3, 1, 4, 2, 0, 3, 1, 4, 2, 0]])
    times = np.cumsum(rng.uniform(20.0, 60.0, size=seqs.shape), axis=1)
    horizon = 300.0
    got = rollout_costs(np.zeros((n, n)), seqs, times, waiting, aboard, rates, horizon)
    for r in range(2):
        ref = _expected_cost_by_steps(seqs[r], times[r], waiting, aboard, rates, horizon)
        assert got[r] == pytest.approx(ref, rel=1e-6)
    # the relaxing rates: with equal start and mean rates it is the constant-rate cost
    same = rollout_costs(np.zeros((n, n)), seqs, times, waiting, aboard, rates, horizon,
                         mean_rates=rates, relax_s=100.0)  # fmt: skip
    assert same == pytest.approx(got, rel=1e-12)
    # rates relaxing from a burst to their means: against the stepper on λ(t)
    mean = rates / 3.0
    relaxed = rollout_costs(np.zeros((n, n)), seqs, times, waiting, aboard, rates, horizon,
                            mean_rates=mean, relax_s=80.0)  # fmt: skip
    for r in range(2):
        ref = _expected_cost_by_steps(seqs[r], times[r], waiting, aboard, rates, horizon,
                                      rate_at=lambda t: mean + (rates - mean) * np.exp(-t / 80.0))  # fmt: skip
        assert relaxed[r] == pytest.approx(ref, rel=1e-5)
    assert (relaxed < got).all()


def _independent_cycle_ad(real, cycle, legs, start_t, warmup, horizon):
    """The AD of a fixed cycle on a sample path, message by message, from its visit times
    (no OnlineSim): pick-up at the first visit of the source after generation, delivery at
    the first visit of the destination after that."""
    n = real.n
    k0 = cycle.index(0)  # the ferry starts at node 0
    cycle = cycle[k0:] + cycle[:k0]
    visits, t, k = [(cycle[0], 0.0)], 0.0, 0
    while t < start_t:
        nxt = cycle[(k + 1) % len(cycle)]
        t += float(legs[cycle[k % len(cycle)], nxt])
        k += 1
        visits.append((nxt, t))
    at = {i: np.array([tt for node, tt in visits if node == i]) for i in range(n)}
    delays = []
    for i in range(n):
        for j in range(n):
            g = real.pair(i, j)
            g = g[(g >= warmup) & (g < horizon)]
            if g.size == 0:
                continue
            pick = at[i][np.searchsorted(at[i], g, side="left")]
            deliver = at[j][np.searchsorted(at[j], pick, side="right")]
            delays.append(deliver - g)
    return float(np.concatenate(delays).mean())


def test_rollout_improves_on_the_cycle_on_the_same_sample_path():
    """The improvement property on the issue's seven-node case, full knowledge: on each of
    three sample paths the fixed cycle's AD, computed independently from its visit times,
    and the rollout's on the same messages (it holds in expectation; measured 0.91-0.98 of
    the cycle on seeds 0-5 over 2 h)."""
    sc = two_villages().scenario
    hours = 1.5
    orc = oracle_cycle(sc)
    cycle = orc.validate(sc)
    ratios = []
    for seed in range(3):
        sim = OnlineSim(sc, horizon_s=3600 * hours, seed=seed)
        base = _independent_cycle_ad(sim.real, cycle, sc.leg_time_s, 3600 * hours + 7200,
                                     sim.warmup_s, sim.horizon_s)  # fmt: skip
        if seed == 0:  # the independent computation is the simulator's fixed cycle
            fixed = run(OnlineSim(sc, horizon_s=3600 * hours, seed=seed), fixed_controller(sc, orc))
            assert fixed.ad_s == pytest.approx(base, rel=1e-9)
        ctl = rollout_controller(sc, orc)
        res = run(sim, ctl)
        assert ctl.deviations > 0 and res.lost == 0
        ratios.append(res.ad_s / base)
    assert max(ratios) < 1.0 and float(np.mean(ratios)) < 0.98, ratios
    # with nothing to gain (no traffic) the rollout flies its base cycle
    idle = RolloutController(cycle, np.asarray(sc.leg_time_s))
    silent = dataclasses.replace(sc, rates=tuple(tuple(0.0 for _ in row) for row in sc.rates))
    run(OnlineSim(silent, horizon_s=600.0, seed=0), idle)
    assert idle.deviations == 0


def test_family_members_are_seeded_and_in_range():
    a, b = family(5, 4), family(5, 4)
    assert [m.scenario for m in a] == [m.scenario for m in b]
    assert a[0].scenario == two_villages().scenario and a[0].scenario.n == 7
    assert member(5, 3).scenario == a[3].scenario  # a member does not depend on the count
    assert member(6, 3).scenario != a[3].scenario
    for m in family(0, 8):
        sc = m.scenario
        assert 6 <= sc.n <= 15 and sc.traffic.model == "onoff"
        assert sc.traffic.mean_off_s >= 3 * sc.traffic.mean_on_s - 1
        assert (sc.traffic.mean_on_s < m.lap_estimate_s) == (m.burst == "short") or m.index == 0


def test_bench_family_table_and_json(capsys):
    with pytest.raises(SystemExit) as exc:
        # family 41: its members 0, 1, 1000 and 1001 have 7, 7, 7 and 6 nodes (quick oracles)
        main(["bench", "adaptive", "--family", "2", "--duration-h", "0.15", "--seed", "41",
              "--controllers", "fixed,rollout", "--json"])  # fmt: skip
    assert exc.value.code in (0, None)
    data = json.loads(capsys.readouterr().out)
    assert data["count"] == 2 and len(data["members"]) == 2
    rows = {(s["controller"], s["knowledge"]): s for s in data["summary"]}
    assert set(rows) == {("fixed", "any")} | {
        ("rollout", k) for k in ("full", "observed", "beacons")
    }
    assert rows["fixed", "any"]["median"] == 1.0 and rows["fixed", "any"]["worst_ci95"] == 0.0
    for r in data["rows"]:
        assert r["ratio"] == pytest.approx(r["ad_s"] / r["fixed_ad_s"])
    for s in data["summary"]:
        sel = [r["ratio"] for r in data["rows"]
               if (r["controller"], r["knowledge"]) == (s["controller"], s["knowledge"])]  # fmt: skip
        assert s["median"] == pytest.approx(float(np.median(sel))) and s["worst"] == max(sel)
        # two members: no 95 % interval exists, so the range, holding the median half the time
        assert s["median_ci95"] == [min(sel), max(sel)] and s["median_ci_coverage"] == 0.5
    # the medians by kind: each over the rows of its members' traffic, burst length or
    # sources when off only
    for m in data["members"]:
        m["off"] = "silent" if m["off_factor"] == 0 else f"{m['off_factor']:g}x"
    assert {r["kind"] for r in data["by_kind"]} == {
        f"{key}={m[key]}" for m in data["members"] for key in ("traffic", "burst", "off")
    }
    for s in data["by_kind"]:
        key, value = s["kind"].split("=")
        sel = [r["ratio"] for r in data["rows"] if r[key] == value
               and (r["controller"], r["knowledge"]) == (s["controller"], s["knowledge"])]  # fmt: skip
        assert s["members"] == len(sel) == sum(m[key] == value for m in data["members"])
        assert s["median"] == pytest.approx(float(np.median(sel)))
    # --first: the same member flown alone gives the same rows (a member does not depend on
    # the others); members that would reach the learners' training members are refused
    with pytest.raises(SystemExit) as exc:
        main(["bench", "adaptive", "--family", "1", "--first", "1", "--duration-h", "0.15",
              "--seed", "41", "--controllers", "fixed,rollout", "--json"])  # fmt: skip
    alone = json.loads(capsys.readouterr().out)
    assert alone["first"] == 1 and [m["index"] for m in alone["members"]] == [1]

    def flown(rows):  # the rows but their wall-clock decision times
        return [{k: v for k, v in r.items() if not k.startswith("decide_ms")} for r in rows]

    assert flown(alone["rows"]) == flown([r for r in data["rows"] if r["member"] == 1])
    with pytest.raises(SystemExit) as exc:
        main(["bench", "adaptive", "--family", "2", "--first", "999"])
    assert exc.value.code == 2 and "--first 999: members 999-1000" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["bench", "adaptive", "--family", "1", "--duration-h", "0.3", "--controllers",
              "fixed,rollout"])  # fmt: skip
    out = capsys.readouterr().out
    assert "median" in out and "worst" in out and "two-villages-relay" in out
    assert "(0%)" in out  # one member: the median's "interval" is the value, covering nothing
    assert out.count("rollout") == 6  # one row per knowledge, in the table and by kind
    # member 0, the case: all-to-all, short bursts, silent when off
    assert "traffic=all (1)" in out and "burst=short (1)" in out and "off=silent (1)" in out
    with pytest.raises(SystemExit) as exc:
        main(["bench", "adaptive", "--family", "3", "--controllers", "fixed,bogus"])
    assert exc.value.code == 2
    assert "--controllers 'bogus'" in capsys.readouterr().err


def test_bench_family_learns_rollout_ps_with_its_guard():
    """rollout-ps: searched on the training member, guarded on the validation member (a
    two-point grid here: the plain rollout and the cost to delivery with two steps)."""
    grid = (RolloutParams(), RolloutParams(1.5, 2, "onoff"))
    data = bench_family(seed=41, count=1, hours=0.15, train=1, train_hours=0.05,
                        controllers=("fixed", "rollout-ps"), grid=grid)  # fmt: skip
    assert data["train_members"] == [1000, 1000] and data["validation_members"] == [1001, 1001]
    assert {(s["controller"], s["knowledge"]) for s in data["summary"]} == {("fixed", "any")} | {
        ("rollout-ps", k) for k in ("full", "observed", "beacons")
    }
    for mode, found in data["searches"].items():  # the guard: accepted only if it validated
        assert found["accepted"] == (found["validation"]["best"] < found["validation"]["plain"])
        assert found["params"] == (found["best"] if found["accepted"] else "c0-L1-gamma")
        assert len(found["train_median"]) == (1 if mode == "full" else 2)


def test_bench_family_same_seed_same_rows():
    kw = {"count": 1, "hours": 0.3, "controllers": ("fixed", "rollout"), "modes": ("beacons",)}
    a, b = bench_family(seed=1, **kw), bench_family(seed=1, **kw)
    assert [r["ad_s"] for r in a["rows"]] == [r["ad_s"] for r in b["rows"]]


def test_rollout_knows_its_knowledge_modes():
    """Every knowledge mode flies (observed and beacons beliefs feed the same costs)."""
    sc = member(0, 3).scenario
    for mode in ("observed", "beacons"):
        res = run(OnlineSim(sc, horizon_s=1800.0, knowledge=Knowledge(mode=mode), seed=0),
                  rollout_controller(sc))  # fmt: skip
        assert res.lost == 0 and res.counted > 0


def test_run_picks_the_row_by_measured_ad():
    """``run``'s comparison recommends the lowest measured AD under the asked knowledge, never
    a row that bought its AD by delivering less, and says how the asked row compares."""
    from mavferry.pipeline.adaptive_report import pick_row

    def row(c, k, ad, delivered=0.99, lost=0, asked=False):
        return {"controller": c, "knowledge": k, "ad_s": ad, "ratio_to_fixed": ad / 100.0,
                "delivery_ratio": delivered, "lost": lost, "asked": asked}  # fmt: skip

    rows = [row("fixed", "any", 100.0), row("td0", "beacons", 159.0, asked=True),
            row("rollout", "beacons", 93.0), row("rollout", "full", 80.0),
            row("replan", "beacons", 60.0, delivered=0.9)]  # fmt: skip
    pick = pick_row(rows, "beacons", "td0")
    assert pick["row"] is rows[2] and pick["controller"] == "rollout"
    assert "0.930 x" in pick["note"] and "td0 is 1.590 x" in pick["note"]
    assert "worse than the fixed cycle" in pick["note"]
    rows[2]["ad_s"] = 101.0
    assert pick_row(rows, "beacons", None)["row"] is rows[0]  # the fixed cycle wins ties/losses


def test_simulate_flies_the_rollout(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "network1-onoff", "--controller", "rollout", "--knowledge", "beacons",
              "--duration-h", "0.2", "--json"])  # fmt: skip
    assert exc.value.code in (0, None)
    data = json.loads(capsys.readouterr().out)
    assert data["controller"] == "rollout" and data["train_s"] is None and data["lost"] == 0
    assert data["estimator"] == "gamma"  # beacons: the drain and two steps, the sim's estimator
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "network1-onoff", "--controller", "rollout", "--from", "x"])
    assert (
        exc.value.code == 2 and "--from: only for a learning controller" in capsys.readouterr().err
    )


def test_simulate_records_the_estimator_flown_and_flies_rollout_plain(capsys):
    """Under observed on/off traffic the rollout flies the onoff estimator: the JSON's
    knowledge_params say so too; rollout-plain keeps the knowledge's own estimator."""
    got = {}
    for name in ("rollout", "rollout-plain"):
        with pytest.raises(SystemExit) as exc:
            main(["simulate", "network1-onoff", "--controller", name, "--knowledge", "observed",
                  "--duration-h", "0.2", "--json"])  # fmt: skip
        assert exc.value.code in (0, None)
        data = json.loads(capsys.readouterr().out)
        assert data["knowledge_params"]["estimator"] == data["estimator"]
        got[name] = data["estimator"]
    assert got == {"rollout": "onoff", "rollout-plain": "gamma"}


@pytest.mark.parametrize(
    ("n", "ranks", "coverage"),
    # the order statistics of the 95 % interval of a median and their exact coverage, as
    # tabulated (Conover 1999, table A3; Hollander & Wolfe): n = 12 → x(3), x(10), 0.961;
    # n = 30 → x(10), x(21), 0.957; n = 6 → x(1), x(6), 0.969
    [(12, (3, 10), 0.9614), (30, (10, 21), 0.9572), (6, (1, 6), 0.9688), (5, (1, 5), 0.9375)],
)
def test_median_ci_is_the_tabulated_order_statistics(n, ranks, coverage):
    from mavferry.dtn.metrics import median_ci

    values = np.random.default_rng(n).permutation(np.arange(1.0, n + 1))  # x(k) = k
    lo, hi, cover = median_ci(values)
    assert (lo, hi) == ranks and cover == pytest.approx(coverage, abs=1e-4)
    # and it covers the true median as often as it says, on a skewed distribution
    rng = np.random.default_rng(7)
    draws = rng.exponential(size=(4000, n))
    hits = [median_ci(d)[0] <= np.log(2.0) <= median_ci(d)[1] for d in draws]
    assert abs(np.mean(hits) - coverage) < 0.02
