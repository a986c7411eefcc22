"""A best-cycle search that scales: a short tour, then local search on the exact AD with
fast move evaluation (issue 12).

Notation: a cycle v_0 … v_{m-1} of node indices, leg k lasting ℓ_k = t(v_k, v_{k+1}),
visit k completing at T_k, lap L. A message i→j generated at s is picked up at the
next visit of i and delivered at the next visit of j after that, at D(s). With
J = ∫_lap Σ λ_ij (D(s) − s) ds the steady-state AD is J / (F L) (F = Σ λ_ij), the same
number as :func:`mavferry.timing.cycles.analytic_ad_idx` (tested).

Per cycle, two (m, N) tables: ``A[c, w]``, the time from the last visit of w at or
before visit c to T_c, and ``R[c, w]``, the time from T_c to the first visit of w
after c.

**Stretch identity.** Making the leg after visit c longer by Δ (no visit added)
changes pair (i, j)'s J by ``Δ (age_ij + delay_ij) + Δ² (1/2 + [delay_ij > L])``,
where, at that point of the lap, ``age_ij`` is the span of generation times still
undelivered (messages i→j in the system ÷ λ_ij) and ``delay_ij`` the delay of a
message generated there. **Inserting node u after visit c** is that stretch with
Δ = t(v_c, u) + t(u, v_{c+1}) − ℓ_c plus two exact corrections: the messages u→j
generated since u's last visit are now picked up at the new visit (earlier
deliveries), and the messages aboard for u are delivered at it. Both need only A,
R and ``A @ λ``, ``R @ λᵀ``, so the AD of *every* insertion (c, u) comes out of one
vectorised O(m N²) pass (:func:`insertion_ads`) instead of m·N evaluations of
O(m N) each — this is what makes 50-200 nodes affordable (the old neighbourhood
lists held O(m² N) cycles: 4.5 GB at 50 nodes).

The search (:func:`search`): descent from each start with, per step, the best of
every insertion, every removal of a repeated visit, and the ``k_moves`` 2-opt
reversals and single-visit relocations that lengthen the lap least (exact AD for
those), then ``kicks`` seeded perturbations of the incumbent (random inserts,
removals and swaps in a window) each followed by the same descent. Deterministic
for a seed (no clock in it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CycleTables:
    """Per-visit tables of a cycle (module docstring)."""

    v: np.ndarray
    """(m,) node of each visit."""
    ell: np.ndarray
    """(m,) leg k's duration, visit k → visit k+1 (s)."""
    lap: float
    """L = Σ ℓ (s)."""
    A: np.ndarray
    """(m, N) time from the last visit of w at or before visit c to T_c (0 for w = v_c)."""
    R: np.ndarray
    """(m, N) time from T_c to the first visit of w strictly after visit c."""
    last: np.ndarray
    """(m, N) index of the last visit of w at or before c."""
    nxt: np.ndarray
    """(m, N) index of the first visit of w strictly after c."""
    J: float
    """∫_lap Σ λ_ij delay ds, so that AD = J / (F L)."""


def tables(legs: np.ndarray, rates: np.ndarray, cycle: Sequence[int] | np.ndarray) -> CycleTables:
    """The tables of ``cycle`` (ValueError when it misses a node)."""
    v = np.asarray(cycle, dtype=np.intp)
    m, n = len(v), legs.shape[0]
    ell = legs[v, np.roll(v, -1)]
    T = np.concatenate(([0.0], np.cumsum(ell)[:-1]))
    lap = float(ell.sum())
    ext = np.concatenate([v, v, v])  # laps -1, 0, +1
    q = np.arange(3 * m)
    hit = ext[:, None] == np.arange(n)[None, :]
    big = 10 * m
    nxt_occ = np.minimum.accumulate(np.where(hit, q[:, None], big)[::-1], axis=0)[::-1]
    last_occ = np.maximum.accumulate(np.where(hit, q[:, None], -big), axis=0)
    text = np.concatenate([T - lap, T, T + lap])
    cs = np.arange(m)
    nq, lq = nxt_occ[cs + m + 1], last_occ[cs + m]
    if (nq >= big).any() or (lq < 0).any():
        raise ValueError("the cycle does not visit every node")
    R = text[nq] - T[:, None]
    A = T[:, None] - text[lq]
    gap = T - text[last_occ[cs + m - 1, v]]  # since the previous visit of v_k
    out_rate = rates.sum(axis=1)
    J = float((out_rate[v] * gap**2 / 2).sum() + (gap * (rates[v] * R).sum(axis=1)).sum())
    return CycleTables(v, ell, lap, A, R, lq % m, nq % m, J)


def valid_cycle(cycle: np.ndarray) -> bool:
    """At least two visits and no node twice in a row (cyclically)."""
    return len(cycle) >= 2 and bool((cycle != np.roll(cycle, -1)).all())


def cycle_ad(legs: np.ndarray, rates: np.ndarray, cycle: Sequence[int] | np.ndarray) -> float:
    """Analytic AD of ``cycle`` (inf when it misses a node or repeats one consecutively)."""
    c = np.asarray(cycle, dtype=np.intp)
    if not valid_cycle(c):
        return math.inf
    try:
        t = tables(legs, rates, c)
    except ValueError:
        return math.inf
    return t.J / (float(rates.sum()) * t.lap)


def insertion_ads(
    legs: np.ndarray, rates: np.ndarray, t: CycleTables, *, chunk: int = 64
) -> np.ndarray:
    """(m, N): the AD after inserting node u right after visit c, for every (c, u), by the
    stretch identity and the two corrections of the module docstring; inf where the
    insertion would put a node twice in a row. O(m N²) time, O(chunk·N²) memory."""
    v, m, n = t.v, len(t.v), legs.shape[0]
    F = float(rates.sum())
    lam_out, lam_in = rates.sum(axis=1), rates.sum(axis=0)
    A, R, L = t.A, t.R, t.lap
    MA = A @ rates  # MA[k, j] = Σ_i A[k, i] λ_ij
    MR = R @ rates.T  # MR[k, i] = Σ_j R[k, j] λ_ij
    cols = np.arange(n)[None, :]
    rows = np.arange(m)[:, None]
    # S[c] = Σ_ij λ_ij (age_ij + delay_ij) just after visit c
    S = A @ lam_in + R @ lam_out + MA[t.last, cols].sum(axis=1) + MR[t.nxt, cols].sum(axis=1)
    fwd = L + 0.5 * t.ell  # a delivery later than this (from T_c) passes the next lap's cut
    back = L - 0.5 * t.ell  # a span back from T_c longer than this contains the last lap's cut
    X = np.empty((m, n))  # X[c, u] = Σ_j λ_uj [delay_uj(c) passes the next cut]
    Y = np.empty((m, n))  # Y[c, u] = Σ_i λ_iu [messages aboard for u span the last cut]
    for a in range(0, m, chunk):
        b = min(m, a + chunk)
        delay = R[a:b, :, None] + R[t.nxt[a:b]]  # (c, i, j): R[c, i] + R[next i, j]
        X[a:b] = np.einsum("cij,ij->ci", delay > fwd[a:b, None, None], rates)
        span = A[a:b, :, None] + A[t.last[a:b]]  # (c, u, i): A[c, u] + A[last u, i]
        Y[a:b] = np.einsum("cui,iu->cu", span > back[a:b, None, None], rates)
    K2 = X.sum(axis=1)
    vn = np.roll(v, -1)
    t1 = legs[v]  # (m, N): t(v_c, u)
    delta = t1 + legs[:, vn].T - t.ell[:, None]
    pick = (A + t1) * (R * lam_out[None, :] + MR[t.nxt, cols] - MR[rows, cols] + delta * X)
    deliv = (R + delta - t1) * (A * lam_in[None, :] + MA[t.last, cols] - MA[rows, cols] + delta * Y)
    J = t.J + delta * S[:, None] + delta**2 * (F / 2 + K2[:, None]) - pick - deliv
    ad = J / (F * (L + delta))
    ad[rows[:, 0], v] = np.inf
    ad[rows[:, 0], vn] = np.inf
    return ad


# ---- tours (lap length only) ---------------------------------------------------------
def tour_length(legs: np.ndarray, tour: Sequence[int] | np.ndarray) -> float:
    """Lap time of ``tour`` (s)."""
    c = np.asarray(tour, dtype=np.intp)
    return float(legs[c, np.roll(c, -1)].sum())


def two_opt(legs: np.ndarray, tour: np.ndarray) -> np.ndarray:
    """Best-improvement 2-opt on the lap length, one vectorised N×N scan per move."""
    c = np.array(tour, dtype=np.intp)
    n = len(c)
    while True:
        a, b = c, np.roll(c, -1)
        d = legs[a[:, None], a[None, :]] + legs[b[:, None], b[None, :]]
        d -= legs[a, b][:, None] + legs[a, b][None, :]
        d = np.triu(d, 2)
        d[0, n - 1] = 0.0
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[i, j] > -1e-9:
            return c
        c[i + 1 : j + 1] = c[i + 1 : j + 1][::-1].copy()


def or_opt(legs: np.ndarray, tour: np.ndarray, max_seg: int = 3) -> tuple[np.ndarray, bool]:
    """The best Or-opt move (a run of 1..``max_seg`` visits moved elsewhere, either way round);
    returns the tour and whether it moved."""
    c = np.array(tour, dtype=np.intp)
    n = len(c)
    best_delta, best = -1e-9, None
    for s_len in range(1, min(max_seg, n - 2) + 1):
        for i in range(n):
            seg = np.take(c, range(i, i + s_len), mode="wrap")
            p, q = c[(i - 1) % n], c[(i + s_len) % n]
            rest = np.take(c, range(i + s_len, i + n), mode="wrap")  # q … p
            gain = legs[p, seg[0]] + legs[seg[-1], q] - legs[p, q]
            x, y = rest[:-1], rest[1:]
            for rev, cost in (
                (False, legs[x, seg[0]] + legs[seg[-1], y] - legs[x, y]),
                (True, legs[x, seg[-1]] + legs[seg[0], y] - legs[x, y]),
            ):
                k = int(np.argmin(cost))
                if cost[k] - gain < best_delta:
                    best_delta = float(cost[k] - gain)
                    best = np.concatenate([rest[: k + 1], seg[::-1] if rev else seg, rest[k + 1 :]])
    return (c, False) if best is None else (best, True)


def short_tour(legs: np.ndarray, *, starts: int = 60) -> np.ndarray:
    """Nearest neighbour from up to ``starts`` evenly spread nodes, each improved by 2-opt and
    Or-opt to a local optimum; the shortest (deterministic)."""
    n = legs.shape[0]
    best: np.ndarray | None = None
    for s0 in sorted({k * n // min(starts, n) for k in range(min(starts, n))}):
        seq = [s0]
        left = np.ones(n, dtype=bool)
        left[s0] = False
        for _ in range(n - 1):
            k = int(np.argmin(np.where(left, legs[seq[-1]], np.inf)))
            seq.append(k)
            left[k] = False
        c = np.array(seq, dtype=np.intp)
        moved = True
        while moved:
            c, moved = or_opt(legs, two_opt(legs, c))
        if best is None or tour_length(legs, c) < tour_length(legs, best) - 1e-9:
            best = c
    assert best is not None
    return best


# ---- AD local search -------------------------------------------------------------------
@dataclass
class SearchStats:
    """What a search did (for benches and docs)."""

    descents: int = 0
    steps: int = 0
    moves: dict[str, int] = field(default_factory=dict)


def descend(
    legs: np.ndarray,
    rates: np.ndarray,
    cycle: Sequence[int] | np.ndarray,
    *,
    max_len: int,
    k_moves: int = 24,
    stats: SearchStats | None = None,
) -> tuple[float, np.ndarray]:
    """Steepest descent on the exact AD from ``cycle`` (which must visit every node).

    Moves per step: every insertion of a node after a visit (:func:`insertion_ads`, while
    shorter than ``max_len``), every removal of a repeated visit, and the ``k_moves``
    2-opt reversals and single-visit relocations that lengthen the lap least."""
    n = legs.shape[0]
    F = float(rates.sum())
    st = stats if stats is not None else SearchStats()
    st.descents += 1
    cur = np.asarray(cycle, dtype=np.intp)
    tab = tables(legs, rates, cur)
    cur_ad = tab.J / (F * tab.lap)
    while True:
        st.steps += 1
        m = len(cur)
        cands: list[tuple[float, str, np.ndarray]] = []
        if m < max_len:
            ins = insertion_ads(legs, rates, tab)
            c, u = np.unravel_index(int(np.argmin(ins)), ins.shape)
            cands.append((float(ins[c, u]), "insert", np.insert(cur, c + 1, u)))
        if m > n:
            counts = np.bincount(cur, minlength=n)
            for p in np.flatnonzero(counts[cur] > 1):
                cand = np.delete(cur, p)
                cands.append((cycle_ad(legs, rates, cand), "remove", cand))
        a, b = cur, np.roll(cur, -1)
        d = legs[a[:, None], a[None, :]] + legs[b[:, None], b[None, :]]
        d -= legs[a, b][:, None] + legs[a, b][None, :]
        iu, ju = np.triu_indices(m, 2)
        for o in np.argsort(d[iu, ju], kind="stable")[:k_moves]:
            i, j = int(iu[o]), int(ju[o])
            if i == 0 and j == m - 1:
                continue
            cand = cur.copy()
            cand[i + 1 : j + 1] = cand[i + 1 : j + 1][::-1]
            cands.append((cycle_ad(legs, rates, cand), "2opt", cand))
        prv = np.roll(cur, 1)
        saved = legs[prv, cur] + legs[cur, b] - legs[prv, b]  # (m,) removing visit p
        cost = (
            legs[cur[None, :], cur[:, None]]
            + legs[cur[:, None], b[None, :]]
            - legs[cur, b][None, :]
        )
        delta = cost - saved[:, None]  # [p, q]: visit p moved between visits q and q+1
        ps = np.arange(m)
        delta[ps, ps] = np.inf
        delta[ps, (ps - 1) % m] = np.inf
        for f in np.argsort(delta, axis=None, kind="stable")[:k_moves]:
            p_, q_ = divmod(int(f), m)
            rest = np.delete(cur, p_)
            cand = np.insert(rest, (q_ if q_ < p_ else q_ - 1) + 1, cur[p_])
            cands.append((cycle_ad(legs, rates, cand), "relocate", cand))
        val, kind, best = min(cands, key=lambda x: x[0]) if cands else (math.inf, "", cur)
        if not val < cur_ad * (1 - 1e-12):
            return cur_ad, cur
        cur = best
        tab = tables(legs, rates, cur)
        cur_ad = tab.J / (F * tab.lap)
        st.moves[kind] = st.moves.get(kind, 0) + 1


def repair(cycle: Sequence[int] | np.ndarray, legs: np.ndarray) -> np.ndarray:
    """Drop consecutive repeats, then insert each missing node where it lengthens the lap least."""
    keep: list[int] = []
    for x in cycle:
        if not keep or int(x) != keep[-1]:
            keep.append(int(x))
    while len(keep) > 1 and keep[-1] == keep[0]:
        keep.pop()
    for u in range(legs.shape[0]):
        if u in keep:
            continue
        a = np.array(keep, dtype=np.intp)
        b = np.roll(a, -1)
        cost = legs[a, u] + legs[u, b] - legs[a, b]
        cost[(a == u) | (b == u)] = np.inf
        keep.insert(int(np.argmin(cost)) + 1, u)
    return np.asarray(keep, dtype=np.intp)


def kick(
    cycle: np.ndarray, n: int, rng: np.random.Generator, *, max_len: int, window: int
) -> list[int]:
    """A seeded perturbation: about window/3 random inserts, removals and swaps of visits in
    a random window of ``window`` positions."""
    cand = [int(x) for x in cycle]
    w0, win = int(rng.integers(len(cand))), min(len(cand), window)
    for _ in range(max(2, win // 3)):
        op = int(rng.integers(3))
        p = (w0 + int(rng.integers(win))) % len(cand)
        if op == 0 and len(cand) < max_len:
            cand.insert(p, int(rng.integers(n)))
        elif op == 1 and len(cand) > n:
            cand.pop(p)
        else:
            q = (w0 + int(rng.integers(win))) % len(cand)
            cand[p], cand[q] = cand[q], cand[p]
    return cand


def search(
    legs: np.ndarray,
    rates: np.ndarray,
    starts: Sequence[Sequence[int] | np.ndarray],
    *,
    max_len: int,
    kicks: int = 32,
    window: int = 64,
    k_moves: int = 24,
    seed: int = 0,
) -> tuple[float, np.ndarray, SearchStats]:
    """Descent from every start (each must visit every node), then ``kicks`` seeded
    perturbations of the incumbent, each descended; the best (AD, cycle, stats)."""
    n = legs.shape[0]
    st = SearchStats()
    best_val, best = math.inf, np.asarray(starts[0], dtype=np.intp)
    for s0 in starts:
        val, c = descend(legs, rates, s0, max_len=max_len, k_moves=k_moves, stats=st)
        if val < best_val:
            best_val, best = val, c
    rng = np.random.default_rng(seed)
    for _ in range(kicks):
        cand = repair(kick(best, n, rng, max_len=max_len, window=window), legs)
        if len(cand) > max_len or not valid_cycle(cand):
            continue
        val, c = descend(legs, rates, cand, max_len=max_len, k_moves=k_moves, stats=st)
        if val < best_val * (1 - 1e-12):
            best_val, best = val, c
    return best_val, best, st


__all__ = [
    "CycleTables",
    "SearchStats",
    "cycle_ad",
    "descend",
    "insertion_ads",
    "kick",
    "repair",
    "search",
    "short_tour",
    "tables",
    "tour_length",
    "two_opt",
    "valid_cycle",
]
