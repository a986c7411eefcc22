"""Sorties: a mission that one battery cannot fly, flown as several (issue 16).

A sortie takes off, flies the next visits of the cycle (whole laps, then the
visits of a part lap), returns home (RTL) and lands; the battery is swapped in
``swap_s``, or charged in (energy used) / ``charge_w``
(:meth:`~mavferry.core.vehicle.VehicleProfile.downtime_s`), and the next sortie
starts at the visit after the last one flown. With ``[sorties] base`` the sorties
take off from and land on that node instead of home (:func:`sortie_scenario`: the
plan's scenario has its home there).
Each sortie is its own mission (ArduPilot rewinds a mission to item 1 at a
disarm), compiled by :func:`~mavferry.mission.compiler.compile_sortie`.

Energy follows :mod:`mavferry.timing.energy` on the multicopter timeline of each
sortie's own items; a sortie may use the pack less its reserve
(:attr:`~mavferry.core.vehicle.VehicleProfile.usable_wh`).

**The AD with downtime.** Operated for ever, a sortie policy (from the visit at
cycle offset o fly n(o) visits) becomes periodic: a loop of sorties that ends
where it began. Its visits, with the legs between them timed by the sorties'
own timelines and the leg across a swap = (last visit → touchdown) + the downtime
of that sortie + (take-off → first visit), form one long cycle, and
:func:`~mavferry.timing.cycles.analytic_ad_cycle` on it is the exact long-run AD
(messages keep arriving while the ferry is on the ground; they wait for the next
visit of their source). :func:`plan_sorties` chooses n(o) to minimise it, and
reports the alternatives it compared ("greedy": every sortie as long as the
pack allows, "whole laps": the most whole laps per sortie).

Touchdown: the plan's timeline (under ``constant``), or under ``multicopter``
the moment RTL reaches home plus ArduCopter's measured loiter and landing
(:meth:`~mavferry.core.vehicle.VehicleProfile.rtl_end_s`, 52.5 s from 40 m; the
timeline and the stub descend at the climb rate, 16 s).
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from mavferry.core import geo
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario
from mavferry.core.vehicle import VehicleProfile
from mavferry.mission.compiler import (
    DEFAULT_ACCEPTANCE_RADIUS_M,
    MAX_JUMPS,
    CompiledMission,
    best_rotation,
    compile_sortie,
)
from mavferry.mission.interpret import Timeline, timeline
from mavferry.mission.items import Mission, mavlink
from mavferry.timing.cycles import analytic_ad_cycle
from mavferry.timing.flight import FlightModel, MulticopterFlight
from mavferry.timing.legs import DEGENERATE_M

#: Policy evaluations the local search of :func:`plan_sorties` may spend.
MAX_EVALUATIONS = 2000


class EnergyError(MavferryError):
    """A plan that the vehicle's battery cannot fly."""


def sortie_scenario(scenario: Scenario) -> Scenario:
    """The scenario as its sorties fly it: with ``[sorties] base`` the home (take-off,
    RTL, landing, the downtime) moved onto the base node; unchanged without one."""
    if scenario.base is None:
        return scenario
    node = scenario.nodes[scenario.index(scenario.base)]
    if (node.lat_deg, node.lon_deg) == (scenario.home_lat_deg, scenario.home_lon_deg):
        return scenario
    return dataclasses.replace(scenario, home_lat_deg=node.lat_deg, home_lon_deg=node.lon_deg)


def pack_words(profile: VehicleProfile) -> str:
    """``5000 mAh at 12.6 V less 20 % reserve``."""
    return (
        f"{profile.battery_mah:g} mAh at {profile.battery_v:g} V less "
        f"{profile.reserve_pct:g} % reserve"
    )


def check_energy(
    energy_wh: float, profile: VehicleProfile, *, where: str, hint: str = "split it with --sorties"
) -> None:
    """EnergyError (exit 2, one line) when ``energy_wh`` exceeds the usable pack."""
    usable = profile.usable_wh
    if usable is not None and energy_wh > usable:
        raise EnergyError(
            f"{where}: the mission needs {energy_wh:.1f} Wh, the pack has {usable:.1f} Wh "
            f"usable ({pack_words(profile)}): {hint}"
        )


def mission_energy_wh(compiled: CompiledMission) -> float:
    """Battery energy of a compiled mission (Wh), on its multicopter timeline."""
    return items_energy_wh(compiled.mission, compiled.scenario, compiled.vehicle)


def items_energy_wh(mission: Mission, scenario: Scenario, profile: VehicleProfile) -> float:
    """Battery energy of any mission flown in ``scenario`` (Wh), on its multicopter timeline."""
    tl = timeline(mission, speed_m_s=scenario.uav.speed_m_s,
                  flight=MulticopterFlight(profile, scenario.wind))  # fmt: skip
    return tl.energy_wh


def touchdown_s(tl: Timeline, flight: FlightModel, alt_m: float) -> float:
    """Touchdown of a mission's timeline ``tl`` (module docstring): its end under
    ``constant``; under ``multicopter`` RTL's arrival over home plus ArduCopter's measured
    loiter and landing when the mission ends with RTL."""
    last = tl.events[-1] if tl.events else None
    rtl = last is not None and last.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
    if flight.kinematics == "multicopter" and last is not None and rtl:
        return last.reached_s + flight.profile.rtl_end_s(alt_m)
    return tl.end_s


@dataclass(frozen=True)
class Sortie:
    """One sortie of a plan."""

    number: int
    """1-based."""
    start: int
    """Cycle offset of its first visit."""
    compiled: CompiledMission
    energy_wh: float
    capacity_wh: float
    visit_done_s: tuple[float, ...]
    """Completion of each visit, from the start of the take-off (the plan's kinematics)."""
    touchdown_s: float
    """Touchdown after the RTL, from the start of the take-off (module docstring)."""
    downtime_s: float
    """Time on the ground after it: ``swap_s``, or its energy / ``charge_w``
    (:meth:`~mavferry.core.vehicle.VehicleProfile.downtime_s`)."""

    @property
    def visits(self) -> int:
        """Waypoint visits flown."""
        return self.compiled.visits

    @property
    def laps(self) -> float:
        """Laps of the cycle flown (visits / cycle length)."""
        return self.visits / len(self.compiled.route)

    @property
    def reserve_pct_left(self) -> float:
        """Share of the pack left at touchdown (%)."""
        return 100.0 * (1.0 - self.energy_wh / self.capacity_wh)


@dataclass(frozen=True)
class SplitChoice:
    """One sortie policy that was compared: its recurring sorties and long-run AD."""

    label: str
    pattern: tuple[tuple[int, int], ...]
    """(start offset, visits) of each sortie of the recurring pattern."""
    ad_s: float

    @property
    def visits(self) -> tuple[int, ...]:
        """Visits of each recurring sortie."""
        return tuple(n for _, n in self.pattern)


@dataclass(frozen=True)
class SortiePlan:
    """A mission split into sorties, with the long-run AD including the swaps."""

    scenario: Scenario
    cycle: Route
    """The cycle as flown (rotated so that offset 0 is nearest home)."""
    sorties: tuple[Sortie, ...]
    """The sorties of the requested plan, in order."""
    pattern: tuple[tuple[int, int], ...]
    """(start offset, visits) of the sorties that recur when the plan is flown for ever."""
    ad_s: float
    """Long-run AD (s) of the recurring pattern, swaps included."""
    ad_without_swaps_s: float
    """The cycle's AD flown without landing (s)."""
    choices: tuple[SplitChoice, ...]
    """The policies compared; the chosen one first."""
    swap_s: float
    usable_wh: float

    def describe(self, choice: SplitChoice) -> str:
        """A recurring pattern in words: ``A…B 6 visits, C…D 5 visits``."""
        m = len(self.cycle)
        parts = [
            f"{self.cycle.nodes[o]}…{self.cycle.nodes[(o + n - 1) % m]} {n} visits"
            for o, n in choice.pattern
        ]
        return ", ".join(parts)

    @property
    def energy_wh(self) -> float:
        """Energy of the whole plan (Wh)."""
        return float(sum(s.energy_wh for s in self.sorties))

    pattern_legs_s: tuple[float, ...] = ()
    """Legs of the long cycle of the recurring pattern (s), the swaps included."""
    pattern_nodes: tuple[int, ...] = ()
    """Node index of each visit of that long cycle."""
    charge_w: float | None = None
    """The charger's power (W) when the pack is charged, not swapped (None: ``swap_s``)."""
    base: str | None = None
    """The node the sorties take off from and land on (``[sorties] base``); None: home."""

    @property
    def downtime_words(self) -> str:
        """``120 s swaps`` or ``charging at 500 W``."""
        if self.charge_w is None:
            return f"{self.swap_s:g} s swaps"
        return f"charging at {self.charge_w:g} W"

    @property
    def cycle_s(self) -> float:
        """Duration of one recurring pattern, swaps included (s)."""
        return float(sum(self.pattern_legs_s))


class _Table:
    """Sorties from every cycle offset: energies, visit times, feasibility (cached)."""

    def __init__(
        self,
        scenario: Scenario,
        cycle: Route,
        flight: FlightModel,
        acceptance_radius_m: float,
        max_visits: int,
    ) -> None:
        self.sc = scenario
        self.cycle = cycle
        self.idx = cycle.validate(scenario)
        self.m = len(self.idx)
        self.flight = flight
        self.profile = profile = flight.profile
        self.acc = acceptance_radius_m
        usable = profile.usable_wh
        if usable is None:
            raise EnergyError("the vehicle declares no battery: set [vehicle] battery_mah")
        self.usable_wh = usable
        self.lap_wh = flight.cycle_energy(scenario, self.idx).lap_wh
        self._direct: dict[tuple[int, int], tuple[float, tuple[float, ...], float]] = {}
        self.max_visits = max_visits
        self.chainable: dict[int, list[int]] = {}
        """Per offset, feasible sorties that end where another can start (set by _search)."""

    def rotated(self, start: int) -> Route:
        return self.cycle.rotated(start % self.m)

    def compile(self, start: int, visits: int) -> CompiledMission:
        return compile_sortie(
            self.sc,
            self.rotated(start),
            visits,
            acceptance_radius_m=self.acc,
            flight=self.flight,
        )

    def _figures(self, start: int, visits: int) -> tuple[float, tuple[float, ...], float]:
        """(energy Wh, visit completion times, touchdown) of one sortie, from its own items."""
        key = (start, visits)
        if key not in self._direct:
            cm = self.compile(start, visits)
            e_wh = mission_energy_wh(cm)
            tl = cm.timeline()
            done = tuple(
                ev.done_s for ev in tl.events if ev.seq > 0 and cm.mission.items[ev.seq].node_id
            )
            touchdown = touchdown_s(tl, self.flight, self.sc.uav.altitude_m)
            self._direct[key] = (e_wh, done, touchdown)
        return self._direct[key]

    @cached_property
    def _pieces(self) -> _Pieces | None:
        """The parts every sortie of four visits or more is made of (:class:`_Pieces`), read
        off the m direct sorties of four visits; None (every sortie timed directly) when a
        leg of the cycle is degenerate or bent around a no-fly zone, where that decomposition does not hold."""
        return _Pieces.read(self)

    def _fast_energy(self, start: int, visits: int) -> float:
        pc = self._pieces
        if pc is None or visits < 4:
            return self._figures(start, visits)[0]
        return pc.energy_wh(start, visits)

    def _fast_figures(self, start: int, visits: int) -> tuple[float, tuple[float, ...], float]:
        pc = self._pieces
        if pc is None or visits < 4:
            return self._figures(start, visits)
        return pc.figures(start, visits)

    def figures(self, start: int, visits: int) -> tuple[float, tuple[float, ...], float]:
        """As :meth:`_figures`; beyond two laps, whole laps are spliced in after the second
        visit (exact: from there on every leg is the cycle's steady one, tested; the first
        visit's legs are not, they depend on the take-off)."""
        start %= self.m
        if visits <= 2 * self.m:
            return self._fast_figures(start, visits)
        extra = (visits - self.m - 1) // self.m  # laps to splice in, leaves base in (m, 2m]
        base = visits - extra * self.m
        e_wh, done, touchdown = self._fast_figures(start, base)
        steady = self.flight.durations_s(self.sc, self.rotated(start))
        lap_s = float(steady.sum())
        inserted = done[1] + np.cumsum(np.tile(np.roll(steady, -1), extra))
        times = (*done[:2], *inserted.tolist(), *(t + extra * lap_s for t in done[2:]))
        return e_wh + extra * self.lap_wh, times, touchdown + extra * lap_s

    def energy_wh(self, start: int, visits: int) -> float:
        """Energy of a sortie (Wh); O(1) beyond two laps (E(o, n + m) = E(o, n) + lap)."""
        start %= self.m
        if visits <= 2 * self.m:
            return self._fast_energy(start, visits)
        extra = (visits - self.m - 1) // self.m
        return self._fast_energy(start, visits - extra * self.m) + extra * self.lap_wh

    def fits(self, start: int, visits: int) -> bool:
        """True when the sortie keeps its reserve."""
        return self.energy_wh(start, visits) <= self.usable_wh

    @cached_property
    def feasible(self) -> list[list[int]]:
        """Per offset, the feasible visit counts worth considering, descending: every one up
        to two laps, and above that the longest of each residue mod m (capped at
        ``max_visits``); E grows by a lap's energy per lap, so those are the candidates."""
        out: list[list[int]] = []
        m, cap = self.m, self.max_visits
        for o in range(m):
            ok = {n for n in range(1, min(2 * m, cap) + 1) if self.fits(o, n)}
            for base in range(m + 1, min(2 * m, cap) + 1):
                if base not in ok or self.lap_wh <= 0:
                    continue
                extra = int((self.usable_wh - self.energy_wh(o, base)) // self.lap_wh)
                n = min(base + extra * m, base + ((cap - base) // m) * m)
                while n > base and not self.fits(o, n):  # float rounding at the edge
                    n -= m
                ok.add(n)
            out.append(sorted(ok, reverse=True))
        return out

    def pattern(self, policy: dict[int, int], start: int = 0) -> list[tuple[int, int]]:
        """The recurring loop of sorties of ``policy`` (offset → visits) entered from ``start``."""
        seen: dict[int, int] = {}
        path: list[tuple[int, int]] = []
        o = start % self.m
        while o not in seen:
            seen[o] = len(path)
            path.append((o, policy[o]))
            o = (o + policy[o]) % self.m
        return path[seen[o] :]

    def legs(self, pattern: list[tuple[int, int]]) -> tuple[np.ndarray, list[int]]:
        """Leg durations and node indices of the long cycle of ``pattern`` (module doc)."""
        durations: list[float] = []
        nodes: list[int] = []
        figs = [self.figures(o, n) for o, n in pattern]
        for k, (o, n) in enumerate(pattern):
            _, done, touchdown = figs[k]
            nodes.extend(self.idx[(o + j) % self.m] for j in range(n))
            durations.extend(float(b - a) for a, b in itertools.pairwise(done))
            nxt_done = figs[(k + 1) % len(pattern)][1]
            down = self.profile.downtime_s(figs[k][0])
            durations.append(touchdown - done[-1] + down + nxt_done[0])
        return np.array(durations), nodes

    def ad(self, pattern: list[tuple[int, int]]) -> float:
        legs, nodes = self.legs(pattern)
        return analytic_ad_cycle(legs, self.sc.rate_matrix, nodes)


@dataclass(frozen=True)
class _Pieces:
    """A sortie (o, n) of n >= 4 visits, cut into parts that do not depend on n.

    Its multicopter legs depend only on the leg's own geometry (from, to, the next
    waypoint) and the state the previous leg ends in, which depends on that leg's
    geometry alone (:meth:`~mavferry.timing.flight.FlightModel.leg`). So from visit 3 to
    visit n-1 every leg is the cycle's steady one, and a sortie is: the *head* (take-off,
    visits 1 and 2, from offset o), the steady legs to positions o+2 … o+n-2, and the
    *tail* (the stopping leg to position j = o+n-1 and the RTL and landing from it). With
    prefix sums of the steady legs, a sortie's energy is O(1) and its schedule O(n),
    instead of compiling and timing its n items (O(m³) over the candidates).
    The parts are read off the direct timelines of the m sorties (o, 4).
    """

    m: int
    head_wh: np.ndarray
    """Per offset o: take-off to the end of visit 2 (Wh)."""
    steady_wh: np.ndarray
    """Per position j: the leg into position j, flown through, hold included (Wh)."""
    tail_wh: np.ndarray
    """Per position j: the stopping leg into j, RTL and landing (Wh)."""
    prefix_wh: np.ndarray
    """Cumulative steady energy over three unrolled laps: prefix[k] = sum steady[< k]."""
    done12_s: np.ndarray
    """Per offset o: completion of visits 1 and 2 (s, shape (m, 2))."""
    steady_s: np.ndarray
    """Per position j: completion of the leg into j after the previous completion (s)."""
    last_s: np.ndarray
    """Per position j: the stopping leg into j, hold included (s)."""
    return_s: np.ndarray
    """Per position j: from the completion of the last visit at j to touchdown (s)."""

    @staticmethod
    def read(table: _Table) -> _Pieces | None:
        m = table.m
        if m < 3:
            return None
        sc = table.sc
        xy = [(sc.nodes[i].lat_deg, sc.nodes[i].lon_deg) for i in table.idx]
        for a, b in itertools.pairwise([*xy, xy[0]]):  # a degenerate leg keeps the state
            if geo.distance_m(a[0], a[1], b[0], b[1]) <= DEGENERATE_M:
                return None
        head_wh, steady_wh, tail_wh = np.zeros(m), np.zeros(m), np.zeros(m)
        done12, steady_s = np.zeros((m, 2)), np.zeros(m)
        last_s, return_s = np.zeros(m), np.zeros(m)
        for o in range(m):
            cm = table.compile(o, 4)
            items = cm.mission.items
            wp = mavlink.MAV_CMD_NAV_WAYPOINT
            if any(it.command == wp and not it.node_id for it in items[1:]):
                return None  # turn points around a no-fly zone
            etl = timeline(cm.mission, speed_m_s=sc.uav.speed_m_s,
                           flight=MulticopterFlight(table.profile, sc.wind))  # fmt: skip
            visit_ev = [
                k for k, ev in enumerate(etl.events) if ev.seq > 0 and items[ev.seq].node_id
            ]
            if len(visit_ev) != 4:
                return None
            e = [ev.energy_wh for ev in etl.events]
            w2, w3 = visit_ev[1], visit_ev[2]
            j2, j3 = (o + 2) % m, (o + 3) % m
            head_wh[o] = sum(e[: w2 + 1])
            steady_wh[j2] = sum(e[w2 + 1 : w3 + 1])
            tail_wh[j3] = sum(e[w3 + 1 :])
            tl = cm.timeline()
            done = [ev.done_s for ev in tl.events if ev.seq > 0 and items[ev.seq].node_id]
            if len(done) != 4:
                return None
            touchdown = touchdown_s(tl, table.flight, sc.uav.altitude_m)
            done12[o] = done[:2]
            steady_s[j2] = done[2] - done[1]
            last_s[j3] = done[3] - done[2]
            return_s[j3] = touchdown - done[3]
        prefix = np.concatenate([[0.0], np.cumsum(np.tile(steady_wh, 3))])
        return _Pieces(m, head_wh, steady_wh, tail_wh, prefix, done12, steady_s, last_s,
                       return_s)  # fmt: skip

    def rotated(self, o0: int) -> _Pieces:
        """The pieces of the cycle rotated to start at offset ``o0`` (position p is p + o0)."""
        steady = np.roll(self.steady_wh, -o0)
        return _Pieces(
            self.m,
            np.roll(self.head_wh, -o0),
            steady,
            np.roll(self.tail_wh, -o0),
            np.concatenate([[0.0], np.cumsum(np.tile(steady, 3))]),
            np.roll(self.done12_s, -o0, axis=0),
            np.roll(self.steady_s, -o0),
            np.roll(self.last_s, -o0),
            np.roll(self.return_s, -o0),
        )

    def energy_wh(self, o: int, n: int) -> float:
        """Energy of the sortie (o, n), 4 <= n <= 2m (Wh): head + steady legs + tail."""
        steady = self.prefix_wh[o + n - 1] - self.prefix_wh[o + 2]
        return float(self.head_wh[o] + steady + self.tail_wh[(o + n - 1) % self.m])

    def figures(self, o: int, n: int) -> tuple[float, tuple[float, ...], float]:
        """(energy, visit completions, touchdown) of the sortie (o, n), n >= 4."""
        m = self.m
        pos = (o + np.arange(2, n - 1)) % m
        steps = np.concatenate([self.steady_s[pos], [self.last_s[(o + n - 1) % m]]])
        d1, d2 = self.done12_s[o]
        later = d2 + np.cumsum(steps)
        done = (float(d1), float(d2), *later.tolist())
        touchdown = float(later[-1] + self.return_s[(o + n - 1) % m])
        return self.energy_wh(o, n), done, touchdown


def _search(table: _Table) -> tuple[dict[int, int], list[SplitChoice]]:
    """The policy of least long-run AD: local search from the greedy and whole-lap
    policies over each offset's m longest feasible sorties."""
    m = table.m
    # Reachability first, O(m): a node whose own out-and-back sortie (take-off, the one
    # visit, RTL) overdraws the pack fails before the O(m²) candidates are formed.
    far = next((o for o in range(m) if not table.fits(o, 1)), None)
    if far is not None:
        raise _no_plan(table, far)
    feas = {o: list(table.feasible[o]) for o in range(m)}
    changed = True
    while changed:  # drop sorties that end where no sortie can start
        changed = False
        for o in range(m):
            keep = [n for n in feas[o] if feas[(o + n) % m]]
            changed |= keep != feas[o]
            feas[o] = keep
    if not feas[0]:
        raise _no_plan(table, next((o for o in range(m) if not table.feasible[o]), 0))
    table.chainable = feas
    options = {o: feas[o][:m] for o in range(m) if feas[o]}
    cache: dict[tuple[tuple[int, int], ...], float] = {}

    def score(policy: dict[int, int]) -> float:
        pat = tuple(table.pattern(policy))
        if pat not in cache:
            cache[pat] = table.ad(list(pat))
        return cache[pat]

    greedy = {o: opts[0] for o, opts in options.items()}
    choices = [SplitChoice("greedy", _visits(table, greedy), score(greedy))]
    starts = [greedy]
    whole = {o: max((n for n in feas[o] if n % m == 0), default=0) for o in options}
    if all(whole.values()):
        starts.append(whole)
        choices.append(SplitChoice("whole laps", _visits(table, whole), score(whole)))
    best, best_ad = greedy, score(greedy)
    evaluations = 0
    for init in starts:
        cur, cur_ad = dict(init), score(init)
        improved = True
        while improved and evaluations < MAX_EVALUATIONS:
            improved = False
            for o, opts in options.items():
                for n in opts:
                    if n == cur[o]:
                        continue
                    cand = {**cur, o: n}
                    evaluations += 1
                    ad = score(cand)
                    if ad < cur_ad - 1e-9:
                        cur, cur_ad, improved = cand, ad, True
        if cur_ad < best_ad - 1e-9:
            best, best_ad = cur, cur_ad
    chosen = SplitChoice("least AD", _visits(table, best), best_ad)
    return best, [chosen, *choices]


def _no_plan(table: _Table, bad: int) -> EnergyError:
    node = table.cycle.nodes[bad]
    return EnergyError(
        f"no sortie plan flies {table.cycle}: a sortie from {node} (take-off, one visit, "
        f"return) needs {table.energy_wh(bad, 1):.2f} Wh, the pack has "
        f"{table.usable_wh:.2f} Wh usable"
    )


def _visits(table: _Table, policy: dict[int, int]) -> tuple[tuple[int, int], ...]:
    return tuple(table.pattern(policy))


def check_reach(scenario: Scenario, flight: FlightModel, *, hint: str) -> None:
    """EnergyError (one line, ending in ``hint``) when some node is beyond the pack: take-off
    from home (or the base), fly to it, RTL and land needs more than the usable energy, so no
    route over every node can be flown in sorties. Nothing to check without a pack. The
    energy is the multicopter law's for ``flight``'s vehicle, in ``flight``'s wind."""
    profile = flight.profile
    usable = profile.usable_wh
    if usable is None:
        return
    sc = sortie_scenario(scenario)
    ring = Route(sc.ids)
    mc = _multicopter(flight)
    need = [
        (mission_energy_wh(compile_sortie(sc, ring.rotated(k), 1, flight=mc)), sc.ids[k])
        for k in range(sc.n)
    ]
    wh, node = max(need)
    if wh > usable:
        far = ", ".join(n for e, n in need if e > usable)
        where = "home" if sc.base is None else f"the base {sc.base}"
        raise EnergyError(
            f"{scenario.name}: {far} out of reach of the pack: a sortie from {where} to {node} "
            f"and back needs {wh:.1f} Wh, the pack has {usable:.1f} Wh usable "
            f"({pack_words(profile)}): {hint}"
        )


def _multicopter(flight: FlightModel) -> FlightModel:
    """``flight`` under the multicopter law (the energy model's), its vehicle and wind kept."""
    if flight.kinematics == "multicopter":
        return flight
    return MulticopterFlight(flight.profile, flight.wind)


def laps_per_battery(scenario: Scenario, route: Route, flight: FlightModel) -> int | None:
    """Whole laps of ``route`` (best rotation) one sortie can fly: take-off, the laps, RTL,
    landing within the usable energy (the multicopter law of ``flight``'s vehicle, in its
    wind); None when the profile declares no battery."""
    if flight.profile.usable_wh is None:
        return None
    scenario = sortie_scenario(scenario)
    cycle = best_rotation(scenario, route)
    table = _Table(scenario, cycle, _multicopter(flight), 2.0, (MAX_JUMPS + 1) * len(cycle))
    whole = [n for n in table.feasible[0] if n % table.m == 0]
    return max(whole, default=0) // table.m


def long_run_plan(
    scenario: Scenario,
    route: Route,
    flight: FlightModel,
    *,
    whole_period: bool = False,
) -> SortiePlan | None:
    """The sortie plan of ``route`` operated for ever (sorties as long as the pack allows,
    split for the least long-run AD); None without a declared battery. ``whole_period``:
    planned over enough laps that its first sorties are exactly one period of its
    recurring pattern (a fleet's vehicles fly that period again and again)."""
    per_pack = laps_per_battery(scenario, route, flight)
    if per_pack is None:
        return None
    laps = per_pack + 2
    for _ in range(6 if whole_period else 1):
        sp = plan_sorties(scenario, route, laps=laps, flight=flight)
        got = tuple((s.start, s.visits) for s in sp.sorties[: len(sp.pattern)])
        if not whole_period or got == sp.pattern:
            return sp
        laps *= 2
    raise AssertionError(f"no whole period of sorties for {route}: {sp.pattern} vs {got}")


def _cut(table: _Table, policy: dict[int, int], total: int, p: VehicleProfile) -> list[Sortie]:
    """The ``total`` visits cut into sorties by ``policy`` (visits of a sortie starting at each
    offset); the last sorties: the rest, or the longest that leaves a startable offset."""
    sorties: list[Sortie] = []
    o, flown = 0, 0
    capacity = p.capacity_wh
    assert capacity is not None
    while flown < total:
        rest = total - flown
        if policy[o] <= rest:
            n = policy[o]
        else:
            n = rest if table.fits(o, rest) else max(x for x in table.chainable[o] if x < rest)
        cm = table.compile(o, n)
        energy = mission_energy_wh(cm)
        if energy > table.usable_wh + 1e-9:  # the splice and the direct timeline disagree
            raise AssertionError(f"sortie {o},{n} needs {energy} Wh > {table.usable_wh}")
        _, done, touchdown = table.figures(o, n)
        sorties.append(
            Sortie(len(sorties) + 1, o, cm, energy, capacity, done, touchdown,
                   p.downtime_s(energy))
        )  # fmt: skip
        flown += n
        o = (o + n) % table.m
    return sorties


#: Laps a sortie plan may cover: each sortie is a mission file, and a plain mission
#: flies at most ``MAX_JUMPS + 1`` laps (ArduPilot's DO_JUMP counter).
MAX_SORTIE_LAPS = 1000


def plan_sorties(
    scenario: Scenario,
    route: Route,
    *,
    laps: int,
    flight: FlightModel,
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M,
    rotate: bool = True,
) -> SortiePlan:
    """Split ``laps`` laps of ``route`` into sorties that each fit the pack, choosing the
    split that minimises the long-run AD with swaps (module docstring).

    EnergyError when the profile declares no battery or some sortie cannot fly one visit.
    """
    p = flight.profile
    scenario = sortie_scenario(scenario)
    if laps < 1:
        raise MavferryError(f"laps = {laps} must be >= 1")
    if laps > MAX_SORTIE_LAPS:
        raise MavferryError(
            f"laps = {laps}: a sortie plan covers at most {MAX_SORTIE_LAPS:,} laps "
            "(one mission file per sortie)"
        )
    cycle = best_rotation(scenario, route) if rotate else route
    table = _Table(scenario, cycle, flight, acceptance_radius_m, laps * len(cycle))
    policy, choices = _search(table)
    # Start the plan where its recurring loop starts: no transient sorties.
    o0 = table.pattern(policy)[0][0]
    m = table.m
    if o0:
        cycle = cycle.rotated(o0)
        chainable = {(o - o0) % m: ns for o, ns in table.chainable.items()}
        pieces = table._pieces
        table = _Table(scenario, cycle, flight, acceptance_radius_m, laps * m)
        if pieces is not None:  # the same sorties, renumbered: not read again
            table.__dict__["_pieces"] = pieces.rotated(o0)
        table.chainable = chainable
        policy = {(o - o0) % m: n for o, n in policy.items()}
        choices = [
            SplitChoice(c.label, tuple(((o - o0) % m, n) for o, n in c.pattern), c.ad_s)
            for c in choices
        ]
    sorties = _cut(table, policy, laps * m, p)
    pattern = table.pattern(policy)
    legs, nodes = table.legs(pattern)
    return SortiePlan(
        scenario=scenario,
        cycle=cycle,
        sorties=tuple(sorties),
        pattern=tuple(pattern),
        ad_s=choices[0].ad_s,
        ad_without_swaps_s=flight.ad(scenario, table.idx),
        choices=tuple(choices),
        swap_s=p.swap_s,
        usable_wh=table.usable_wh,
        pattern_legs_s=tuple(float(x) for x in legs),
        pattern_nodes=tuple(nodes),
        charge_w=p.charge_w,
        base=scenario.base,
    )


__all__ = [
    "MAX_EVALUATIONS",
    "EnergyError",
    "Sortie",
    "SortiePlan",
    "SplitChoice",
    "check_energy",
    "check_reach",
    "items_energy_wh",
    "laps_per_battery",
    "long_run_plan",
    "mission_energy_wh",
    "pack_words",
    "plan_sorties",
    "sortie_scenario",
    "touchdown_s",
]
