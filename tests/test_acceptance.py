"""The learners' acceptance test (issue 12): a learned route is never worse than its
reference; where the policy's own route is worse, the result is the reference, labelled."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavferry.dtn.metrics import analytic_ad
from mavferry.dtn.model import FerryModel
from mavferry.learners import td0
from mavferry.learners.anchored import AnchoredAgent
from mavferry.learners.benchrun import issue_scenario
from mavferry.learners.common import CheckedExtraction, Reference, accept, learned_extraction
from mavferry.learners.registry import load_agent
from mavferry.pipeline.train import train_and_compare
from mavferry.planners.baselines import round_robin, tsp
from mavferry.planners.compare import planner_label
from mavferry.planners.extract import extract_route


def test_a_worse_policy_route_gives_the_reference_labelled_with_both_ads(tmp_path) -> None:
    """Zero weights make the anchored policy myopic (eq. 7 with V = 0): its route is worse
    than the reference's, so the result is the reference, labelled, and a saved model
    re-extracts the same labelled result."""
    sc = issue_scenario(8, seed=0, kind="hot")
    ref = tsp(sc)
    ref_ad = analytic_ad(sc, ref)
    agent = AnchoredAgent(
        FerryModel.of(sc, beta=0.001), ref.indices(sc), w=np.zeros(4), reference="tsp"
    )
    own = agent.extract_policy(sc)
    assert own.ad_s > ref_ad * 1.001  # the policy really is worse (inf: it misses nodes)
    ex = learned_extraction(sc, agent)
    assert isinstance(ex, CheckedExtraction)
    assert ex.how == "reference" and ex.from_reference and ex.settled and ex.covers
    assert ex.route == ref.canonical() and ex.ad_s == pytest.approx(ref_ad)
    doc = ex.acceptance()
    assert doc["accepted"] is False and doc["reference"] == "tsp"
    assert doc["reference_ad_s"] == pytest.approx(ref_ad) and doc["policy_ad_s"] == own.ad_s
    assert doc["policy_route"] == list(own.route.nodes)
    agent.save(tmp_path)
    back = learned_extraction(sc, load_agent(tmp_path, sc))
    assert back.how == "reference" and back.route == ex.route


def test_a_policy_route_no_worse_than_the_reference_is_kept() -> None:
    sc = issue_scenario(8, seed=0, kind="hot")
    model = FerryModel.of(sc, beta=0.001)
    agent = AnchoredAgent(model, tsp(sc).indices(sc))
    own = agent.extract_policy(sc)
    rr = Reference("round-robin", tuple(range(sc.n)))
    assert own.ad_s < analytic_ad(sc, round_robin(sc))
    ex = accept(sc, model, own, rr)
    assert not ex.from_reference and ex.how == own.how and ex.route == own.route
    assert ex.ad_s == own.ad_s and ex.acceptance()["accepted"] is True


def test_td0_on_the_five_node_uniform_network_is_never_worse_than_tsp(tmp_path) -> None:
    """Uniform traffic on 5 nodes, where the TSP tour is optimal (best-cycle finds nothing
    better): the seed's td0 (position features, default config) learns a route 2.7 % worse
    than TSP (618.75 s against 602.71 s); the result must not be, and must say where it
    comes from; ``train --from`` gives the same."""
    sc = issue_scenario(5, seed=4, kind="uniform")
    ad_tsp = analytic_ad(sc, tsp(sc))
    rep = train_and_compare(sc, "td0", laps=5)
    ex = rep.extraction
    assert isinstance(ex, CheckedExtraction) and ex.reference == "tsp"
    assert rep.result is not None and rep.result.config["features"] == "position"
    assert ex.ad_s <= ad_tsp * (1 + 1e-9)
    assert rep.learned["ad_s"] == pytest.approx(ex.ad_s)
    doc = rep.to_json()
    assert doc["acceptance"]["reference_ad_s"] == pytest.approx(ad_tsp)
    assert math.isfinite(doc["acceptance"]["policy_ad_s"])
    # with this seed the policy's own route is worse (618.75 s): the reference is the result
    assert ex.from_reference
    if ex.from_reference:
        assert doc["extraction"] == "reference" and doc["acceptance"]["accepted"] is False
        assert ex.route == tsp(sc).canonical() and ex.policy_ad_s > ad_tsp
        assert "reference route (tsp" in rep.how() and rep.warning() is None
        # the tables name whose route the learner's row flies
        assert planner_label(rep.rows[0]) == "td0 (reference: tsp route)"
    else:  # the policy's own route: not worse than TSP by the assertion above
        assert planner_label(rep.rows[0]) == "td0"
        assert doc["extraction"] == "cycle" and doc["acceptance"]["accepted"] is True
    rep.result.agent.save(tmp_path)
    back = learned_extraction(sc, td0.TD0Agent.load(tmp_path / "td0.npz", sc))
    assert back.how == ex.how and back.route == ex.route


def test_a_model_saved_without_a_reference_loads_without_the_test(tmp_path) -> None:
    sc = issue_scenario(5, seed=4, kind="uniform")
    agent = td0.TD0Agent(FerryModel.of(sc))
    agent.save(tmp_path)
    back = td0.TD0Agent.load(tmp_path / "td0.npz", sc)
    assert back.reference is None
    ex = learned_extraction(sc, back)
    assert not isinstance(ex, CheckedExtraction)
    assert ex.route == extract_route(sc, back.model, back.policy).route


def test_anchored_td0_is_never_worse_than_its_anchor() -> None:
    sc = issue_scenario(14, seed=0, kind="hot")
    res = td0.train(td0.TD0Config(episodes=2, max_steps=30, anchor="tsp", seed=1), sc)
    ex = res.extraction
    assert isinstance(ex, CheckedExtraction) and ex.reference == "tsp"
    assert ex.ad_s <= analytic_ad(sc, tsp(sc)) * (1 + 1e-9)
    assert ex.how == ("reference" if ex.from_reference else ex.policy.how)  # type: ignore[union-attr]


def test_anchored_td0_keeps_the_best_policy_of_its_betas() -> None:
    """One learner per β (anchor_beta, more_betas), each the same as trained alone; the
    policy kept is the one whose route is best by the exact AD (settled first)."""
    sc = issue_scenario(14, seed=0, kind="hot")
    kw = {"episodes": 2, "max_steps": 30, "anchor": "tsp", "seed": 1}
    both = td0.train(td0.TD0Config(**kw, more_betas=(0.0003,)), sc)  # type: ignore[arg-type]
    alone = [
        td0.train(td0.TD0Config(**kw, anchor_beta=b, more_betas=()), sc)  # type: ignore[arg-type]
        for b in (0.001, 0.0003)
    ]
    assert all(r.steps == 60 for r in alone) and both.steps == 120
    pols = [r.extraction.policy for r in alone]  # type: ignore[attr-defined]
    best = min(range(2), key=lambda i: (not pols[i].settled, pols[i].ad_s))
    assert both.extraction.policy_ad_s == pols[best].ad_s  # type: ignore[attr-defined]
    assert both.agent.model.beta == (0.001, 0.0003)[best]


@pytest.mark.sitl
@pytest.mark.slow
def test_run_says_when_it_flies_the_reference_route(tmp_path) -> None:
    """The whole run on the 5-node network above: the row, the log, report.md and
    report.json name the reference route it flies, not the learner's."""
    from mavferry.pipeline.run import RunOptions, run

    sc = issue_scenario(5, seed=4, kind="uniform")
    lines: list[str] = []
    rep = run(sc, tmp_path / "run", RunOptions(laps=5, battery="none"), log=lines.append)
    row = rep.train.rows[0]
    assert row["learned"] and row["route_from"] == "reference: tsp"
    assert row["route"] == list(tsp(sc).canonical().nodes)
    assert any(line.startswith("note: route from the reference route (tsp") for line in lines)
    md = rep.report_md.read_text()
    assert "| td0 (reference: tsp route) (flown) |" in md or "| td0 (reference: tsp route) |" in md
    assert rep.to_json()["routes"][0]["route_from"] == "reference: tsp"
