"""``mavferry bench adaptive --family``: online controllers on a family of generated on/off
scenarios (issue 26), each as its ratio to the oracle fixed cycle on the same messages.

For family ``seed`` (:func:`mavferry.dtn.family.family`), members 0 … count−1 are the
evaluation set (member 0: the issue's two villages and a relay); the learned controllers
are trained on members 1000 … 1000 + train−1 of the same family, which the evaluation never
sees (generalisation to unseen networks): ``rollout-ps`` chooses its parameters by direct
policy search there (:func:`mavferry.learners.online.search_rollout_policy`) and checks the
choice on the validation members 1000 + train … 1000 + 2·train−1 (the guard); the older
``rollout-ls`` (ridge correction of the scores, on request) is fitted on the training members;
``rollout`` flies :data:`mavferry.planners.online.ROLLOUT_DEFAULTS` (family 0's choice),
``rollout-plain`` the plain rollout, ``rollout-mb`` ``rollout``'s variants with a second base
(the cycle skipping idle nodes, :mod:`mavferry.planners.multibase`), ``rollout-inf``
``rollout``'s variants scored over an infinite horizon (:mod:`mavferry.planners.infinite`).
Every controller × knowledge flies every evaluation member for ``hours`` on the same seeded
traffic as the fixed cycle.

The ratio R = AD_c / AD_fixed and its 95 % CI come from the paired batch means of the two
flights (same messages, same 20 batches of generation time): with a_b, f_b the batch ADs,
d_b = a_b − R f_b, the half-width is t₀.₉₇₅(B−1) · sd(d) / (√B · mean(f)) (the delta method
for a ratio of means). Per row (controller × knowledge): the median and the worst ratio over
the members, the worst's CI, and how many members are above 1 beyond their CI.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mavferry.core.errors import MavferryError
from mavferry.dtn.family import Member, family
from mavferry.dtn.metrics import median_ci, t975
from mavferry.dtn.online import KNOWLEDGE_MODES, Controller, Knowledge, OnlineResult, OnlineSim, run
from mavferry.learners.online import (
    ROLLOUT_GRID,
    CorrectedRollout,
    CorrectionConfig,
    PolicySearch,
    RolloutCorrection,
    RolloutParams,
    search_rollout_policy,
    train_correction,
)
from mavferry.pipeline.simulate import check_volume, make_controller
from mavferry.planners.infinite import infinite_controller
from mavferry.planners.multibase import multibase_controller
from mavferry.planners.online import fixed_controller, oracle_cycle, rollout_controller

#: Controllers of the family bench by default (td0, dqn, replan on request: --controllers).
FAMILY_CONTROLLERS: tuple[str, ...] = ("fixed", "rollout-plain", "rollout", "rollout-ps")
#: Every controller the family bench can fly.
FAMILY_CHOICES: tuple[str, ...] = (
    "fixed", "replan", "rollout-plain", "rollout", "rollout-mb", "rollout-inf", "rollout-ps",
    "rollout-ls", "td0", "dqn",
)  # fmt: skip
#: Default budget (docs/adaptive.md: about ten minutes on 2 loaded cores).
FAMILY_COUNT = 30
FAMILY_HOURS = 3.0
FAMILY_TRAIN = 12
FAMILY_TRAIN_HOURS = 2.0
#: First member index of the training set.
TRAIN_START = 1000


def ratio_ci(res: OnlineResult, fixed: OnlineResult) -> tuple[float, float]:
    """(AD_c / AD_fixed, its 95 % half-width from the paired batch means; module docstring)."""
    r = res.ad_s / fixed.ad_s
    a = np.asarray(res.batch_ad_s, dtype=float)
    f = np.asarray(fixed.batch_ad_s, dtype=float)
    ok = np.isfinite(a) & np.isfinite(f)
    if ok.sum() < 2:
        return r, math.inf
    d = a[ok] - r * f[ok]
    half = (
        t975(int(ok.sum()) - 1) * float(d.std(ddof=1)) / math.sqrt(ok.sum()) / float(f[ok].mean())
    )
    return float(r), float(half)


def _train(
    modes: tuple[str, ...], count: int, hours: float, seed: int, progress: Callable[[str], None]
) -> dict[str, RolloutCorrection]:
    train_members = [m.scenario for m in family(seed, count, start=TRAIN_START)]
    out = {}
    for mode in modes:
        progress(f"training the rollout's correction under {mode} on {count} members")
        out[mode] = train_correction(
            train_members, Knowledge(mode=mode),  # type: ignore[arg-type]
            CorrectionConfig(hours=hours, seed=seed), rollout_controller,
        )  # fmt: skip
    return out


def _knowledge(mode: str, params: RolloutParams | None = None) -> Knowledge:
    est = "gamma" if params is None or mode == "full" else params.estimator
    return Knowledge(mode=mode, estimator=est)  # type: ignore[arg-type]


def _search(
    modes: tuple[str, ...], count: int, hours: float, seed: int, progress: Callable[[str], None],
    grid_all: tuple[RolloutParams, ...] = ROLLOUT_GRID,
) -> dict[str, PolicySearch]:  # fmt: skip
    """:func:`search_rollout_policy` per knowledge mode on the training members, the guard
    on the validation members (module docstring); under ``full`` the estimator is moot."""
    train = [m.scenario for m in family(seed, count, start=TRAIN_START)]
    val = [m.scenario for m in family(seed, count, start=TRAIN_START + count)]
    horizon = 3600.0 * hours
    fixed: dict[str, OnlineResult] = {}

    def ratios(scs: list[Any], mode: str, p: RolloutParams) -> list[float]:
        out = []
        for sc in scs:
            if sc.name not in fixed:
                fixed[sc.name] = run(OnlineSim(sc, horizon_s=horizon, seed=seed),
                                     fixed_controller(sc, oracle_cycle(sc)))  # fmt: skip
            res = run(
                OnlineSim(sc, horizon_s=horizon, knowledge=_knowledge(mode, p), seed=seed),
                p.controller(sc, oracle_cycle(sc)),
            )
            out.append(res.ad_s / fixed[sc.name].ad_s)
        return out

    found = {}
    for mode in modes:
        grid = tuple(p for p in grid_all if mode != "full" or p.estimator == "gamma")
        progress(f"policy search of rollout-ps under {mode}: {len(grid)} points x {count} members")
        found[mode] = search_rollout_policy(
            grid, lambda p, m=mode: ratios(train, m, p), lambda p, m=mode: ratios(val, m, p)
        )
    return found


def bench_family(
    *,
    seed: int = 0,
    count: int = FAMILY_COUNT,
    hours: float = FAMILY_HOURS,
    train: int = FAMILY_TRAIN,
    train_hours: float = FAMILY_TRAIN_HOURS,
    controllers: tuple[str, ...] = FAMILY_CONTROLLERS,
    modes: tuple[str, ...] = KNOWLEDGE_MODES,
    progress: Callable[[str], None] = lambda what: None,
    grid: tuple[RolloutParams, ...] = ROLLOUT_GRID,
    first: int = 0,
) -> dict[str, Any]:
    """The family bench (module docstring): ``rows`` per member × controller × knowledge,
    ``summary`` per controller × knowledge, the members and the training (``grid``: the
    points of ``rollout-ps``'s search, the plain rollout first). ``first``: the members are
    ``first`` … ``first + count − 1`` (fresh members for an out-of-sample check; they must
    stay below the training members, from 1000)."""
    bad = [c for c in controllers if c not in FAMILY_CHOICES]
    if bad:
        raise MavferryError(f"--controllers {bad[0]!r}: choose from {', '.join(FAMILY_CHOICES)}")
    if count < 1 or not hours > 0 or train < 1 or not train_hours > 0:
        raise MavferryError("--family-count, --hours, --train and --train-hours must be > 0")
    if first < 0 or first + count > TRAIN_START:
        raise MavferryError(
            f"--first {first}: members {first}-{first + count - 1} must lie in 0-{TRAIN_START - 1} "
            f"(the learners train on members from {TRAIN_START})"
        )
    t0 = time.monotonic()
    members = family(seed, count, start=first)
    corrections: dict[str, RolloutCorrection] = {}
    if "rollout-ls" in controllers:
        corrections = _train(modes, train, train_hours, seed, progress)
    searches: dict[str, PolicySearch] = {}
    if "rollout-ps" in controllers:
        searches = _search(modes, train, train_hours, seed, progress, grid)
    train_s = time.monotonic() - t0
    rows: list[dict[str, Any]] = []
    for m in members:
        rows += _fly_member(m, controllers, modes, hours, seed, corrections, searches, progress)
    summary = summarise(rows)
    return {
        "bench": "adaptive-family",
        "seed": seed,
        "count": count,
        "first": first,
        "hours": hours,
        "train_members": [TRAIN_START, TRAIN_START + train - 1],
        "validation_members": [TRAIN_START + train, TRAIN_START + 2 * train - 1],
        "train_hours": train_hours,
        "train_s": train_s,
        "corrections": {k: v.to_json() for k, v in corrections.items()},
        "searches": {k: v.to_json() for k, v in searches.items()},
        "members": [m.to_json() for m in members],
        "rows": rows,
        "summary": summary,
        "by_kind": summarise_by_kind(rows),
        "wall_s": time.monotonic() - t0,
    }


def _fly_member(
    m: Member, controllers: tuple[str, ...], modes: tuple[str, ...], hours: float, seed: int,
    corrections: dict[str, RolloutCorrection], searches: dict[str, PolicySearch],
    progress: Callable[[str], None],
) -> list[dict[str, Any]]:  # fmt: skip
    sc = m.scenario
    horizon = 3600.0 * hours
    check_volume(sc, horizon, 3600.0)
    progress(f"{sc.name}: oracle cycle and fixed")
    oracle = oracle_cycle(sc)
    fixed = run(OnlineSim(sc, horizon_s=horizon, seed=seed), fixed_controller(sc, oracle))
    rows = [_row(m, "fixed", "any", fixed, fixed)] if "fixed" in controllers else []
    for mode in modes:
        know = Knowledge(mode=mode)  # type: ignore[arg-type]
        for name in controllers:
            if name == "fixed":
                continue
            ctl: Controller
            fly_know = know
            if name in ("rollout", "rollout-plain"):
                ctl = rollout_controller(sc, oracle, plain=name == "rollout-plain")
            elif name == "rollout-mb":
                ctl = multibase_controller(sc, oracle)
            elif name == "rollout-inf":
                ctl = infinite_controller(sc, oracle)
            elif name == "rollout-ps":
                p = searches[mode].params
                ctl = p.controller(sc, oracle, name="rollout-ps")
                fly_know = _knowledge(mode, p)
            elif name == "rollout-ls":
                ctl = CorrectedRollout(
                    rollout_controller(sc, oracle, plain=True), corrections[mode]
                )
            else:
                ctl, _ = make_controller(sc, name, know, seed=seed, oracle=oracle)
            res = run(OnlineSim(sc, horizon_s=horizon, knowledge=fly_know, seed=seed), ctl)
            rows.append(_row(m, name, mode, res, fixed))
    return rows


def _row(m: Member, name: str, mode: str, res: OnlineResult, fixed: OnlineResult) -> dict[str, Any]:
    r, half = ratio_ci(res, fixed)
    return {"member": m.index, "scenario": m.scenario.name, "traffic": m.traffic,
            "burst": m.burst, "off": off_kind(m), "controller": name, "knowledge": mode,
            "ad_s": res.ad_s, "ad_ci95_s": res.ad_ci95_s, "fixed_ad_s": fixed.ad_s,
            "ratio": r, "ratio_ci95": half, "delivery_ratio": res.delivery_ratio,
            "fixed_delivery_ratio": fixed.delivery_ratio, "lost": res.lost,
            "decide_ms_mean": res.decide_ms_mean, "decide_ms_max": res.decide_ms_max}  # fmt: skip


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per controller × knowledge: median ratio with its distribution-free 95 % CI over the
    members (:func:`mavferry.dtn.metrics.median_ci`: how far another family of the same
    distribution could put it), the worst ratio and its CI, members above 1 beyond their CI,
    the worst delivery ratio against the fixed cycle's, the mean decision."""
    keys: list[tuple[str, str]] = []
    for r in rows:
        if (r["controller"], r["knowledge"]) not in keys:
            keys.append((r["controller"], r["knowledge"]))
    out = []
    for c, k in keys:
        sel = [r for r in rows if r["controller"] == c and r["knowledge"] == k]
        ratios = np.array([r["ratio"] for r in sel])
        worst = sel[int(np.argmax(ratios))]
        lo, hi, cover = median_ci(ratios)
        out.append({
            "controller": c, "knowledge": k, "members": len(sel),
            "median": float(np.median(ratios)), "median_ci95": [lo, hi],
            "median_ci_coverage": cover, "worst": worst["ratio"],
            "worst_ci95": worst["ratio_ci95"], "worst_scenario": worst["scenario"],
            "above_1_beyond_ci": sum(1 for r in sel if r["ratio"] - r["ratio_ci95"] > 1.0),
            "delivery_drop_max": max(r["fixed_delivery_ratio"] - r["delivery_ratio"] for r in sel),
            "lost": sum(r["lost"] for r in sel),
            "decide_ms_mean": float(np.nanmean([r["decide_ms_mean"] for r in sel])),
            "decide_ms_max": float(np.nanmax([r["decide_ms_max"] for r in sel])),
        })  # fmt: skip
    return out


#: What the family's medians are split by (:func:`summarise_by_kind`): the traffic pattern
#: (``all``-to-all or ``local``), the bursts (``short`` or ``long`` against a lap) and the
#: sources when off (:func:`off_kind`).
KIND_KEYS: tuple[str, ...] = ("traffic", "burst", "off")


def off_kind(m: Member) -> str:
    """``silent`` when the member's sources send nothing when off, else the share they still
    send (``0.1x``): such sources are bursty only in part."""
    f = m.scenario.traffic.off_factor
    return "silent" if f == 0.0 else f"{f:g}x"


def summarise_by_kind(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per controller × knowledge × member kind (every value of :data:`KIND_KEYS` among the
    rows): the members of that kind, their median ratio and its distribution-free 95 % CI.
    A family's median is a mix of its kinds; this says which kind it comes from
    (docs/adaptive.md: all-to-all traffic and sources that still send when off are where
    reordering buys least)."""
    out = []
    for key in KIND_KEYS:
        for value in sorted({r[key] for r in rows}):
            part = [r for r in rows if r[key] == value]
            for s in summarise(part):
                out.append({"kind": f"{key}={value}", "controller": s["controller"],
                            "knowledge": s["knowledge"], "members": s["members"],
                            "median": s["median"], "median_ci95": s["median_ci95"],
                            "median_ci_coverage": s["median_ci_coverage"]})  # fmt: skip
    return out


__all__ = [
    "FAMILY_CHOICES",
    "FAMILY_CONTROLLERS",
    "FAMILY_COUNT",
    "FAMILY_HOURS",
    "FAMILY_TRAIN",
    "FAMILY_TRAIN_HOURS",
    "KIND_KEYS",
    "bench_family",
    "off_kind",
    "ratio_ci",
    "summarise",
    "summarise_by_kind",
]
