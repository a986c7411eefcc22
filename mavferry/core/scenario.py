"""Scenario files: TOML in, validated frozen dataclasses out.

A scenario names the ground nodes (WGS84), the UAV (speed, cruise altitude, hover time
at a node), the launch point, the traffic (rates and their model, outages), and
optionally the ``[vehicle]`` profile and pack, the ``[wind]``, the ``[sorties]`` base,
the fleet size and the airspace; docs/scenarios.md ("Fields", "Supported range") is the
format, key by key. Every problem with a file becomes a :class:`ScenarioError` whose
message names the file and the field, e.g. ``missions/x.toml: nodes[2].lat = 123.0 is
outside [-90, 90]``.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mavferry.core import geo, limits
from mavferry.core.airspace import (
    MAX_ZONE_POINTS,
    MAX_ZONES,
    Airspace,
    AirspaceError,
    LegGeometry,
    Zone,
    leg_geometry,
    polygon_problem,
)
from mavferry.core.errors import MavferryError, read_user_text
from mavferry.core.io import bundled_scenario, dumps_json, unknown_scenario_hint
from mavferry.core.vehicle import VehicleProfile
from mavferry.core.wind import CALM, MAX_WIND_M_S, Wind, WindError, make_wind

#: Nodes closer than this are one place: a zero-length leg has no meaningful timing.
MIN_NODE_SEPARATION_M = 1.0


class ScenarioError(MavferryError):
    """A scenario file or dictionary that does not describe a valid scenario."""


@dataclass(frozen=True)
class Node:
    """A static ground node (a village, a sensor, a relief post)."""

    id: str
    lat_deg: float
    lon_deg: float


@dataclass(frozen=True)
class Uav:
    """The ferry: constant ground speed, cruise altitude above home, hover per visit."""

    speed_m_s: float
    altitude_m: float
    hover_s: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``rates[i][j]`` is the i→j message rate (msg/s)."""

    name: str
    uav: Uav
    nodes: tuple[Node, ...]
    rates: tuple[tuple[float, ...], ...]
    home_lat_deg: float
    home_lon_deg: float
    source: str = field(default="<memory>", compare=False)
    vehicle: VehicleProfile = field(default_factory=VehicleProfile)
    """The multicopter timing profile (``[vehicle]``), used under ``--kinematics multicopter``."""
    uavs: int = 1
    """Ferries in the fleet (``[fleet] uavs``, 1 ≤ K ≤ N; see mavferry.dtn.fleet)."""
    traffic: Traffic = field(default_factory=lambda: Traffic())
    """How the rates vary in time (``[traffic] model``, periods, ``[[outages]]``); default Poisson."""
    base: str | None = None
    """``[sorties] base``: the node every sortie takes off from and lands on, where the pack is
    swapped or charged (issue 16); None: the scenario's home (see mavferry.mission.sorties)."""
    wind: Wind = CALM
    """The wind the plan is made for (``[wind]`` or ``--wind``, issue 23; mavferry.timing.wind)."""
    airspace: Airspace = field(default_factory=Airspace)
    """``[[no_fly]]`` zones and ``[airspace]`` (issue 24): legs bend around the zones
    (:attr:`geometry`), so every distance and leg time below is the detour's."""

    # ---- derived, cached (frozen dataclasses allow cached_property) ----
    @property
    def n(self) -> int:
        """Number of nodes."""
        return len(self.nodes)

    @property
    def ids(self) -> tuple[str, ...]:
        """Node ids in scenario order."""
        return tuple(node.id for node in self.nodes)

    def index(self, node_id: str) -> int:
        """Position of ``node_id`` in scenario order (ScenarioError if unknown)."""
        try:
            return self.ids.index(node_id)
        except ValueError:
            raise ScenarioError(
                f"unknown node {node_id!r} (scenario {self.name!r} has {', '.join(self.ids)})"
            ) from None

    @cached_property
    def rate_matrix(self) -> np.ndarray:
        """Rates as an (N, N) float array, row = source, column = destination (read-only)."""
        arr = np.array(self.rates, dtype=float)
        arr.setflags(write=False)
        return arr

    @property
    def total_rate(self) -> float:
        """F = Σ λ_ij, messages per second over the whole network."""
        return float(self.rate_matrix.sum())

    @cached_property
    def geometry(self) -> LegGeometry | None:
        """The legs around the no-fly zones (:mod:`mavferry.core.airspace`): places 0..N-1
        are the nodes, place N is home; None when the scenario declares no zone nor area
        (every leg a straight geodesic)."""
        if self.airspace.empty:
            return None
        places = [(n.lat_deg, n.lon_deg) for n in self.nodes]
        places.append((self.home_lat_deg, self.home_lon_deg))
        names = [f"nodes[{k}] ({n.id!r})" for k, n in enumerate(self.nodes)] + ["home"]
        return leg_geometry(self.airspace, tuple(places), tuple(names))

    def leg_turns(self, i: int, j: int) -> tuple[tuple[float, float], ...]:
        """Turn points (lat, lon) of the leg from node ``i`` to node ``j`` (index ``n`` is home);
        empty for a straight leg."""
        g = self.geometry
        return () if g is None else g.turns(i, j)

    @cached_property
    def distance_m(self) -> np.ndarray:
        """(N, N) leg lengths between nodes in metres (read-only): geodesics, or the sum of
        the geodesics between the turn points of a leg bent around a no-fly zone."""
        if self.geometry is not None:
            return np.asarray(self.geometry.length_m[: self.n, : self.n])
        d = geo.distance_matrix_m([n.lat_deg for n in self.nodes], [n.lon_deg for n in self.nodes])
        d.setflags(write=False)
        return d

    @cached_property
    def leg_azimuths_deg(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, N) forward azimuth leaving node i on the leg to j, and (N, N) direction of
        travel arriving at j: of the leg's first and last segment when it is bent (the
        corners at the nodes); the diagonal is 0."""
        n = self.n
        depart, arrive = np.zeros((n, n)), np.zeros((n, n))
        for i in range(n):
            for j in range(n):
                if i == j:
                    continue
                turns = self.leg_turns(i, j)
                a = (self.nodes[i].lat_deg, self.nodes[i].lon_deg)
                b = (self.nodes[j].lat_deg, self.nodes[j].lon_deg)
                first, last = (turns[0], turns[-1]) if turns else (b, a)
                depart[i, j] = geo.inverse(*a, *first)[0]
                arrive[i, j] = (geo.inverse(*last, *b)[1] + 180.0) % 360.0
        depart.setflags(write=False)
        arrive.setflags(write=False)
        return depart, arrive

    @cached_property
    def leg_time_s(self) -> np.ndarray:
        """(N, N) action durations t_a = d/v + hover_s; the diagonal is 0 (read-only)."""
        t = self.distance_m / self.uav.speed_m_s + self.uav.hover_s
        np.fill_diagonal(t, 0.0)
        t.setflags(write=False)
        return t

    @cached_property
    def home_distance_m(self) -> np.ndarray:
        """(N,) distance from home to each node in metres (read-only): around the zones."""
        if self.geometry is not None:
            return np.asarray(self.geometry.length_m[self.n, : self.n])
        d = np.array(
            [
                geo.distance_m(self.home_lat_deg, self.home_lon_deg, n.lat_deg, n.lon_deg)
                for n in self.nodes
            ]
        )
        d.setflags(write=False)
        return d


def network_fingerprint(scenario: Scenario) -> str:
    """The network's identity for saved models: a SHA-256 (16 hex digits) of its node ids,
    positions and traffic rates, in scenario order. The name, the UAV and the vehicle
    profile are not part of it (a saved model records its own timing model)."""
    doc = {
        "nodes": [[n.id, n.lat_deg, n.lon_deg] for n in scenario.nodes],
        "rates": [list(row) for row in scenario.rates],
    }
    if not scenario.airspace.empty:  # zones change every leg (absent: the old fingerprint)
        doc["airspace"] = repr(scenario.airspace)
    text = dumps_json(doc)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- traffic models

TrafficModel = Literal["poisson", "onoff", "schedule"]
TRAFFIC_MODELS: tuple[str, ...] = ("poisson", "onoff", "schedule")
#: Default length of a ``schedule`` day (s).
DAY_S = 86_400.0


@dataclass(frozen=True)
class Period:
    """One piece of a ``schedule`` day: from ``start_s`` (into the day) to the next period's
    start, every rate out of source i is the scenario's rate times ``factors[i]``."""

    start_s: float
    factors: tuple[float, ...]


@dataclass(frozen=True)
class Outage:
    """Node ``node`` (index) is down over [start_s, end_s): it generates nothing and has no radio."""

    node: int
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Traffic:
    """How the scenario's rates λ_ij vary in time (generated by :mod:`mavferry.dtn.traffic`).

    - ``poisson``: constant rates λ_ij (every file before issue 18);
    - ``onoff``: each *source node* alternates on (λ_ij) and off (``off_factor`` · λ_ij) with
      exponential sojourns of means ``mean_on_s`` and ``mean_off_s``; in the long run it is
      on a share p_on = mean_on / (mean_on + mean_off) of the time;
    - ``schedule``: piecewise-constant factors per source over a day of ``day_s`` seconds
      that repeats, t = 0 being the start of a day.

    ``outages`` apply under every model.
    """

    model: TrafficModel = "poisson"
    mean_on_s: float = 0.0
    mean_off_s: float = 0.0
    off_factor: float = 0.0
    day_s: float = DAY_S
    periods: tuple[Period, ...] = ()
    outages: tuple[Outage, ...] = ()

    @property
    def p_on(self) -> float:
        """Long-run share of time a source is on (1 unless ``onoff``)."""
        if self.model != "onoff":
            return 1.0
        return self.mean_on_s / (self.mean_on_s + self.mean_off_s)

    def mean_factors(self, n: int) -> np.ndarray:
        """(n,) long-run factor of each source's rates (outages left out):
        onoff ``p_on + (1 - p_on) · off_factor``; schedule Σ_p (length_p / day_s) · factors_p."""
        if self.model == "onoff":
            return np.full(n, self.p_on + (1.0 - self.p_on) * self.off_factor)
        if self.model == "schedule":
            starts = [p.start_s for p in self.periods] + [self.day_s]
            out = np.zeros(n)
            for k, p in enumerate(self.periods):
                out += (starts[k + 1] - starts[k]) / self.day_s * np.asarray(p.factors)
            return out
        return np.ones(n)


_TRAFFIC_MODEL_KEYS = {"model", "mean_on_s", "mean_off_s", "off_factor", "day_s", "periods"}
_MODEL_ONLY = {"mean_on_s": "onoff", "mean_off_s": "onoff", "off_factor": "onoff",
               "day_s": "schedule", "periods": "schedule"}  # fmt: skip
_PERIOD_KEYS = {"start_s", "factor", "sources"}
_OUTAGE_KEYS = {"node", "start_s", "end_s"}


def _traffic_model(v: _Validator, data: dict[str, Any], ids: list[str]) -> Traffic:
    """``[traffic] model`` and its keys, and ``[[outages]]`` (issue 18)."""
    tbl = data["traffic"]
    model = tbl.get("model", "poisson")
    if model not in TRAFFIC_MODELS:
        v.fail("traffic.model", f"= {model!r} is not one of {', '.join(TRAFFIC_MODELS)}")
    for key, owner in _MODEL_ONLY.items():
        if key in tbl and model != owner:
            v.fail(f"traffic.{key}", f"applies only to model = {owner!r} (model is {model!r})")
    kw: dict[str, Any] = {"model": model}
    if model == "onoff":
        kw["mean_on_s"] = v.number(
            tbl, "mean_on_s", "traffic.mean_on_s", lo=limits.MIN_SOJOURN_S, hi=limits.MAX_TRAFFIC_S
        )
        kw["mean_off_s"] = v.number(
            tbl, "mean_off_s", "traffic.mean_off_s", lo=0.0, hi=limits.MAX_TRAFFIC_S
        )
        kw["off_factor"] = v.number(
            tbl, "off_factor", "traffic.off_factor", default=0.0, lo=0.0, hi=1.0
        )
    elif model == "schedule":
        day = v.number(
            tbl, "day_s", "traffic.day_s", default=DAY_S, lo=limits.MIN_DAY_S,
            hi=limits.MAX_TRAFFIC_S,
        )  # fmt: skip
        raw = tbl.get("periods")
        if not isinstance(raw, list) or not raw or not all(isinstance(p, dict) for p in raw):
            v.fail("traffic.periods", "is missing or not an array of tables ([[traffic.periods]])")
        assert isinstance(raw, list)
        periods: list[Period] = []
        for k, p in enumerate(raw):
            where = f"traffic.periods[{k}]"
            v.keys(p, _PERIOD_KEYS, where)
            start = v.number(p, "start_s", f"{where}.start_s", lo=0.0, hi=day)
            if k == 0 and start != 0.0:
                v.fail(f"{where}.start_s", f"= {start} must be 0 (the first period starts the day)")
            if k > 0 and start <= periods[-1].start_s:
                v.fail(f"{where}.start_s", f"= {start} must be after the previous period's start")
            if start >= day:
                v.fail(f"{where}.start_s", f"= {start} must be before day_s = {day}")
            factor = v.number(
                p, "factor", f"{where}.factor", default=1.0, lo=0.0, hi=limits.MAX_TRAFFIC_FACTOR
            )
            factors = [factor] * len(ids)
            per = p.get("sources", {})
            if not isinstance(per, dict):
                v.fail(f"{where}.sources", "must be a table of node id = factor")
            for node_id in per:
                i = _node_ref(v, ids, node_id, f"{where}.sources.{node_id}")
                factors[i] = factor * v.number(
                    per, node_id, f"{where}.sources.{node_id}", lo=0.0,
                    hi=limits.MAX_TRAFFIC_FACTOR,
                )  # fmt: skip
            periods.append(Period(start_s=start, factors=tuple(factors)))
        kw["day_s"] = day
        kw["periods"] = tuple(periods)
    raw_out = data.get("outages", [])
    if not isinstance(raw_out, list) or not all(isinstance(o, dict) for o in raw_out):
        v.fail("outages", "must be an array of tables ([[outages]])")
    outages: list[Outage] = []
    for k, o in enumerate(raw_out):
        where = f"outages[{k}]"
        v.keys(o, _OUTAGE_KEYS, where)
        node = _node_ref(v, ids, v.string(o, "node", f"{where}.node"), f"{where}.node")
        start = v.number(o, "start_s", f"{where}.start_s", nonneg=True)
        end = v.number(o, "end_s", f"{where}.end_s", nonneg=True)
        if end <= start:
            v.fail(f"{where}.end_s", f"= {end} must be after start_s = {start}")
        outages.append(Outage(node=node, start_s=start, end_s=end))
    kw["outages"] = tuple(outages)
    return Traffic(**kw)


# --------------------------------------------------------------------------- loading

_TOP_KEYS = {
    "name",
    "description",
    "uav",
    "home",
    "nodes",
    "traffic",
    "vehicle",
    "fleet",
    "outages",
    "sorties",
    "wind",
    "no_fly",
    "airspace",
}
_VEHICLE_POSITIVE = (
    "speed_cap_m_s", "accel_m_s2", "jerk_m_s3", "radius_m", "climb_m_s", "accel_z_m_s2"
)  # fmt: skip
_VEHICLE_NONNEG = ("takeoff_delay_s", "airframe_overhead")
#: Battery and power model (issue 16), see mavferry.core.vehicle.VehicleProfile.
_BATTERY_POSITIVE = (
    "battery_mah", "battery_v", "hover_power_w", "charge_w", "climb_power_factor", "descent_m_s",
    "land_speed_m_s", "land_power_factor",
)  # fmt: skip
_BATTERY_NONNEG = (
    "swap_s", "cruise_k2_s2_m2", "cruise_k4_s4_m4", "land_alt_low_m", "land_settle_s",
    "rtl_loiter_s",
)  # fmt: skip
#: Upper bounds of the battery keys (a 1000 Ah pack, a day on the ground, ...).
_BATTERY_MAX = {
    "battery_mah": 1e6, "battery_v": 1000.0, "hover_power_w": 1e6, "charge_w": 1e6, "climb_power_factor": 10.0,
    "descent_m_s": 50.0, "land_speed_m_s": 50.0, "land_power_factor": 10.0, "swap_s": 86400.0,
    "cruise_k2_s2_m2": 1.0, "cruise_k4_s4_m4": 1.0, "land_alt_low_m": 1000.0,
    "land_settle_s": 600.0, "rtl_loiter_s": 600.0,
}  # fmt: skip
#: The smallest positive battery value (below it times and energies overflow).
_BATTERY_TINY = 0.01
_VEHICLE_KEYS = {
    "angle_max_deg", "reserve_pct", *_VEHICLE_POSITIVE, *_VEHICLE_NONNEG,
    *_BATTERY_POSITIVE, *_BATTERY_NONNEG,
}  # fmt: skip
_UAV_KEYS = {"speed_m_s", "altitude_m", "hover_s"}
_HOME_KEYS = {"lat", "lon"}
_NODE_KEYS = {"id", "lat", "lon"}
_TRAFFIC_KEYS = {"rates", "default_rate", "flows", *_TRAFFIC_MODEL_KEYS}
_FLOW_KEYS = {"from", "to", "rate"}


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """``tomllib.loads`` with every parser failure as one ScenarioError line: invalid TOML,
    an integer of more than 4,300 digits (ValueError), nesting too deep (RecursionError)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{where}: invalid TOML: arrays or tables nested too deep") from None
    except (ValueError, MemoryError) as exc:  # e.g. int digits limit
        raise ScenarioError(f"{where}: invalid TOML: {str(exc).split(':')[0][:120]}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (ScenarioError naming file and field)."""
    where = str(path)
    text = read_user_text(path, "scenario", ScenarioError, max_bytes=limits.MAX_SCENARIO_BYTES)
    return scenario_from_dict(parse_toml(text, where), source=where)


def load_vehicle(path: str | Path) -> VehicleProfile:
    """Read a vehicle profile file (``--vehicle FILE``): TOML with a ``[vehicle]`` table,
    the keys of a scenario's (optional ``name``/``description``; a scenario file works too
    when it has one)."""
    where = str(path)
    text = read_user_text(path, "vehicle", ScenarioError, max_bytes=limits.MAX_SCENARIO_BYTES)
    data = parse_toml(text, where)
    v = _Validator(where)
    if not isinstance(data.get("vehicle"), dict):
        v.fail("vehicle", "is missing or not a table (a vehicle file holds a [vehicle] table)")
    if not {"uav", "nodes"} & set(data):
        v.keys(data, {"name", "description", "vehicle"}, "")
    return _vehicle(v, data)


def scenario_from_dict(data: dict[str, Any], *, source: str = "<memory>") -> Scenario:
    """Validate a parsed scenario (the TOML's dictionary) into a :class:`Scenario`."""
    v = _Validator(source)
    v.keys(data, _TOP_KEYS, "")
    name = v.string(data, "name", "name", max_chars=limits.MAX_NAME_CHARS)
    if "description" in data:
        v.string(data, "description", "description", max_chars=limits.MAX_TEXT_CHARS, text=True)
    uav = _uav(v, data)
    nodes = _nodes(v, data)
    home_lat, home_lon = _home(v, data, nodes)
    ids = [n.id for n in nodes]
    rates = _traffic(v, data, ids)  # the checks in this order: the first error is reported
    vehicle = _vehicle(v, data) if "vehicle" in data else VehicleProfile()
    uavs = _fleet_uavs(v, data, len(nodes))
    traffic = _traffic_model(v, data, ids)
    sc = Scenario(
        name=name,
        uav=uav,
        nodes=tuple(nodes),
        rates=tuple(tuple(row) for row in rates),
        home_lat_deg=home_lat,
        home_lon_deg=home_lon,
        source=source,
        vehicle=vehicle,
        uavs=uavs,
        traffic=traffic,
        base=_sorties_base(v, data, ids),
        wind=_wind(v, data) if "wind" in data else CALM,
        airspace=_airspace(v, data, (home_lat, home_lon), uav.altitude_m),
    )
    try:
        sc.geometry  # noqa: B018 (builds the legs: a place in a zone, an unreachable pair)
    except AirspaceError as exc:
        v.fail("", str(exc))
    long_run = traffic.mean_factors(sc.n) @ np.asarray(sc.rate_matrix).sum(axis=1)
    if not long_run > 0.0:  # every AD is a ratio over the long-run traffic
        v.fail(
            "traffic",
            f"under model = {traffic.model!r} carries no messages in the long run (every "
            "source's long-run factor times its rates is 0): there is nothing to ferry",
        )
    return sc


def _uav(v: _Validator, data: dict[str, Any]) -> Uav:
    uav_tbl = v.table(data, "uav", "uav")
    v.keys(uav_tbl, _UAV_KEYS, "uav")
    speed = v.number(
        uav_tbl, "speed_m_s", "uav.speed_m_s", positive=True, lo=limits.MIN_SPEED_M_S,
        hi=limits.MAX_SPEED_M_S,
    )  # fmt: skip
    alt = v.number(uav_tbl, "altitude_m", "uav.altitude_m", positive=True, hi=limits.MAX_ALTITUDE_M)
    hover = v.number(
        uav_tbl, "hover_s", "uav.hover_s", default=0.0, nonneg=True, hi=limits.MAX_HOLD_S
    )
    return Uav(speed_m_s=speed, altitude_m=alt, hover_s=hover)


def _nodes(v: _Validator, data: dict[str, Any]) -> list[Node]:
    """``[[nodes]]``: 2 to MAX_NODES distinct ids, each pair one place apart at most
    MAX_DISTANCE_M."""
    nodes_raw = data.get("nodes")
    if not isinstance(nodes_raw, list) or not all(isinstance(x, dict) for x in nodes_raw):
        v.fail("nodes", "is missing or not an array of tables ([[nodes]])")
    assert isinstance(nodes_raw, list)
    if len(nodes_raw) < 2:
        v.fail("nodes", f"has {len(nodes_raw)} node(s); a ferry needs at least 2")
    if len(nodes_raw) > limits.MAX_NODES:
        v.fail(
            "nodes",
            f"has {len(nodes_raw):,} nodes; mavferry plans for at most {limits.MAX_NODES} "
            "(see docs/scenarios.md, supported range)",
        )
    nodes: list[Node] = []
    seen: dict[str, int] = {}
    for k, raw in enumerate(nodes_raw):
        v.keys(raw, _NODE_KEYS, f"nodes[{k}]")
        node_id = v.string(raw, "id", f"nodes[{k}].id", max_chars=limits.MAX_ID_CHARS)
        if node_id == "*" or set(node_id) & set(",;") or node_id.strip() != node_id:
            v.fail(  # ',' separates a route's ids, ';' a fleet's routes, '*' is every node
                f"nodes[{k}].id", f"= {node_id!r} may not be '*', contain ',' or ';' or pad spaces"
            )
        if node_id in seen:
            v.fail(f"nodes[{k}].id", f"= {node_id!r} duplicates nodes[{seen[node_id]}].id")
        seen[node_id] = k
        lat = v.number(raw, "lat", f"nodes[{k}].lat", lo=-90.0, hi=90.0)
        lon = v.number(raw, "lon", f"nodes[{k}].lon", lo=-180.0, hi=180.0)
        nodes.append(Node(node_id, lat, lon))

    # at most MAX_NODES nodes (checked above), so every pair at once is cheap
    dist = geo.distance_matrix_m([n.lat_deg for n in nodes], [n.lon_deg for n in nodes])
    for k, node in enumerate(nodes):
        for j in range(k):
            other, d = nodes[j], float(dist[k, j])
            if d < MIN_NODE_SEPARATION_M:
                v.fail(
                    f"nodes[{k}]",
                    f"({node.id!r}) is {d:.2f} m from nodes[{j}] ({other.id!r}): nodes closer than "
                    f"{MIN_NODE_SEPARATION_M:g} m are one place (merge them)",
                )
            if d > limits.MAX_DISTANCE_M:
                v.fail(
                    f"nodes[{k}]",
                    f"({node.id!r}) is {d / 1000:,.1f} km from nodes[{j}] ({other.id!r}): "
                    f"nodes may be at most {limits.MAX_DISTANCE_M / 1000:g} km apart",
                )
    return nodes


def _home(v: _Validator, data: dict[str, Any], nodes: list[Node]) -> tuple[float, float]:
    """``[home]`` within MAX_DISTANCE_M of every node; default: the first node."""
    if "home" not in data:
        return nodes[0].lat_deg, nodes[0].lon_deg
    home_tbl = v.table(data, "home", "home")
    v.keys(home_tbl, _HOME_KEYS, "home")
    home_lat = v.number(home_tbl, "lat", "home.lat", lo=-90.0, hi=90.0)
    home_lon = v.number(home_tbl, "lon", "home.lon", lo=-180.0, hi=180.0)
    for k, node in enumerate(nodes):
        d = geo.distance_m(home_lat, home_lon, node.lat_deg, node.lon_deg)
        if d > limits.MAX_DISTANCE_M:
            v.fail(
                "home",
                f"is {d / 1000:,.1f} km from nodes[{k}] ({node.id!r}): every node must be "
                f"within {limits.MAX_DISTANCE_M / 1000:g} km of home",
            )
    return home_lat, home_lon


def _fleet_uavs(v: _Validator, data: dict[str, Any], n: int) -> int:
    """``[fleet] uavs = K`` (issue 17), 1 to the ``n`` nodes; default 1."""
    if "fleet" not in data:
        return 1
    fleet = v.table(data, "fleet", "fleet")
    v.keys(fleet, {"uavs"}, "fleet")
    raw = fleet.get("uavs", 1)
    if isinstance(raw, bool) or not isinstance(raw, int):
        v.fail("fleet.uavs", f"= {raw!r} is not an integer")
    if not 1 <= raw <= n:
        v.fail("fleet.uavs", f"= {raw} must be between 1 and the {n} nodes")
    return int(raw)


#: The largest value of each [vehicle] key (the positive keys are also at least
#: ``_VEHICLE_MIN`` or ``_VEHICLE_TINY``, the others at least 0).
_VEHICLE_MAX = {
    "speed_cap_m_s": limits.MAX_SPEED_M_S,
    "accel_m_s2": 100.0,
    "jerk_m_s3": 1000.0,
    "radius_m": 1000.0,
    "climb_m_s": 50.0,
    "accel_z_m_s2": 100.0,
    "takeoff_delay_s": 600.0,
    "airframe_overhead": 10.0,
}
_VEHICLE_MIN = {"speed_cap_m_s": limits.MIN_SPEED_M_S}
#: The smallest positive [vehicle] value: below it, durations overflow (1e-300 m/s²).
_VEHICLE_TINY = 0.01


def _vehicle(v: _Validator, data: dict[str, Any]) -> VehicleProfile:
    tbl = v.table(data, "vehicle", "vehicle")
    v.keys(tbl, _VEHICLE_KEYS, "vehicle")
    kw: dict[str, Any] = {}
    if "angle_max_deg" in tbl:
        kw["angle_max_deg"] = v.number(tbl, "angle_max_deg", "vehicle.angle_max_deg", lo=1, hi=89)
    for key in _VEHICLE_POSITIVE:
        if key in tbl:
            lo = _VEHICLE_MIN.get(key, _VEHICLE_TINY)
            kw[key] = v.number(
                tbl, key, f"vehicle.{key}", positive=True, lo=lo, hi=_VEHICLE_MAX[key]
            )
    for key in _VEHICLE_NONNEG:
        if key in tbl:
            kw[key] = v.number(tbl, key, f"vehicle.{key}", nonneg=True, hi=_VEHICLE_MAX[key])
    _battery(v, tbl, kw)
    return VehicleProfile(**kw)


def _battery(v: _Validator, tbl: dict[str, Any], kw: dict[str, Any]) -> None:
    """The battery and power-model keys of ``[vehicle]`` into ``kw`` (issue 16)."""
    for key in (*_BATTERY_POSITIVE, *_BATTERY_NONNEG):
        if key in tbl:
            positive = key in _BATTERY_POSITIVE
            lo = _BATTERY_TINY if positive else 0.0
            kw[key] = v.number(
                tbl, key, f"vehicle.{key}", positive=positive, nonneg=True, lo=lo,
                hi=_BATTERY_MAX[key],
            )  # fmt: skip
    if "swap_s" in tbl and "charge_w" in tbl:
        v.fail(
            "vehicle.charge_w",
            "and vehicle.swap_s are both given: the pack is either swapped (swap_s) or charged "
            "(charge_w) between sorties, give one",
        )
    if "reserve_pct" in tbl:
        reserve = v.number(tbl, "reserve_pct", "vehicle.reserve_pct", lo=0, hi=100)
        if reserve >= 100:
            v.fail("vehicle.reserve_pct", f"= {reserve:g} must be < 100 (nothing left to fly on)")
        kw["reserve_pct"] = reserve


def _wind(v: _Validator, data: dict[str, Any]) -> Wind:
    """``[wind]`` (issue 23): speed_m_s, from_deg (degrees true it blows from), gust_m_s."""
    tbl = v.table(data, "wind", "wind")
    v.keys(tbl, {"speed_m_s", "from_deg", "gust_m_s"}, "wind")
    speed = v.number(tbl, "speed_m_s", "wind.speed_m_s", nonneg=True, lo=0, hi=MAX_WIND_M_S)
    from_deg = v.number(tbl, "from_deg", "wind.from_deg", default=0.0 if speed == 0 else None,
                        lo=0, hi=360)  # fmt: skip
    gust = None
    if "gust_m_s" in tbl:
        gust = v.number(tbl, "gust_m_s", "wind.gust_m_s", lo=speed, hi=MAX_WIND_M_S)
    try:
        return make_wind(speed, from_deg, gust_m_s=gust, source="scenario", where="wind")
    except WindError as exc:
        v.fail("", str(exc))
        raise


_ZONE_KEYS = {"name", "points", "center", "radius_m"}
_AIRSPACE_KEYS = {"margin_m", "area", "area_radius_m", "ceiling_m"}


def _latlon_list(v: _Validator, raw: Any, where: str) -> tuple[tuple[float, float], ...]:
    """``[[lat, lon], ...]`` checked point by point."""
    if not isinstance(raw, list) or not raw:
        v.fail(where, "must be a non-empty array of [lat, lon] pairs")
    if len(raw) > MAX_ZONE_POINTS:
        v.fail(where, f"has {len(raw):,} points; at most {MAX_ZONE_POINTS}")
    return tuple(_latlon(v, p, f"{where}[{k}]") for k, p in enumerate(raw))


def _latlon(v: _Validator, raw: Any, where: str) -> tuple[float, float]:
    if not isinstance(raw, list) or len(raw) != 2:
        v.fail(where, f"= {raw!r} must be a [lat, lon] pair")
    pair = {"lat": raw[0], "lon": raw[1]}
    lat = v.number(pair, "lat", f"{where}[0] (lat)", lo=-90.0, hi=90.0)
    lon = v.number(pair, "lon", f"{where}[1] (lon)", lo=-180.0, hi=180.0)
    return lat, lon


def _airspace(
    v: _Validator, data: dict[str, Any], home: tuple[float, float], altitude_m: float
) -> Airspace:
    """``[[no_fly]]`` and ``[airspace]`` (issue 24); the geometric checks (a place inside a
    zone, an unreachable pair) come with :attr:`Scenario.geometry`."""
    raw = data.get("no_fly", [])
    if not isinstance(raw, list) or not all(isinstance(z, dict) for z in raw):
        v.fail("no_fly", "must be an array of tables ([[no_fly]])")
    if len(raw) > MAX_ZONES:
        v.fail("no_fly", f"has {len(raw):,} zones; mavferry plans around at most {MAX_ZONES}")
    zones: list[Zone] = []
    for k, z in enumerate(raw):
        where = f"no_fly[{k}]"
        v.keys(z, _ZONE_KEYS, where)
        name = v.string(z, "name", f"{where}.name") if "name" in z else f"zone {k + 1}"
        label = f"{where} ({name!r})"
        if ("points" in z) == ("center" in z):
            v.fail(label, "needs either points = [[lat, lon], ...] or center = [lat, lon]")
        if "points" in z:
            if "radius_m" in z:
                v.fail(f"{label}.radius_m", "applies only to a circle (center = [lat, lon])")
            pts = _latlon_list(v, z["points"], f"{label}.points")
            why = polygon_problem(pts)
            if why is not None:
                v.fail(f"{label}.points", why)
            zones.append(Zone(name, points=pts))
        else:
            center = _latlon(v, z["center"], f"{label}.center")
            r = v.number(
                z, "radius_m", f"{label}.radius_m", positive=True, hi=limits.MAX_DISTANCE_M
            )
            zones.append(Zone(name, center=center, radius_m=r))
    tbl: dict[str, Any] = v.table(data, "airspace", "airspace") if "airspace" in data else {}
    v.keys(tbl, _AIRSPACE_KEYS, "airspace")
    margin = v.number(tbl, "margin_m", "airspace.margin_m", default=0.0, nonneg=True, hi=10_000.0)
    area: tuple[tuple[float, float], ...] = ()
    radius: float | None = None
    if "area" in tbl and "area_radius_m" in tbl:
        v.fail("airspace.area", "and airspace.area_radius_m are both given: give one")
    if "area" in tbl:
        area = _latlon_list(v, tbl["area"], "airspace.area")
        why = polygon_problem(area)
        if why is not None:
            v.fail("airspace.area", why)
    if "area_radius_m" in tbl:
        radius = v.number(
            tbl, "area_radius_m", "airspace.area_radius_m", positive=True,
            hi=limits.MAX_DISTANCE_M,
        )  # fmt: skip
    ceiling: float | None = None
    if "ceiling_m" in tbl:
        ceiling = v.number(tbl, "ceiling_m", "airspace.ceiling_m", positive=True,
                           hi=limits.MAX_ALTITUDE_M)  # fmt: skip
        if altitude_m > ceiling:
            v.fail(
                "uav.altitude_m",
                f"= {altitude_m:g} m is above airspace.ceiling_m = {ceiling:g} m",
            )
    return Airspace(
        zones=tuple(zones), margin_m=margin, area=area, area_radius_m=radius,
        area_center=home if radius is not None else None, ceiling_m=ceiling,
    )  # fmt: skip


def _sorties_base(v: _Validator, data: dict[str, Any], ids: list[str]) -> str | None:
    """``[sorties] base = "NODE"``: where every sortie lands and takes off (issue 16)."""
    if "sorties" not in data:
        return None
    tbl = v.table(data, "sorties", "sorties")
    v.keys(tbl, {"base"}, "sorties")
    if "base" not in tbl:
        return None
    base = v.string(tbl, "base", "sorties.base", max_chars=limits.MAX_ID_CHARS)
    if base not in ids:
        v.fail("sorties.base", f"= {base!r} is not a node id ({', '.join(ids)})")
    return base


def _traffic(v: _Validator, data: dict[str, Any], ids: list[str]) -> list[list[float]]:
    n = len(ids)
    tbl = v.table(data, "traffic", "traffic")
    v.keys(tbl, _TRAFFIC_KEYS, "traffic")
    if "rates" in tbl:
        if "default_rate" in tbl or "flows" in tbl:
            v.fail("traffic", "give either 'rates' or 'default_rate'/'flows', not both")
        matrix = tbl["rates"]
        if not isinstance(matrix, list) or len(matrix) != n:
            got = len(matrix) if isinstance(matrix, list) else type(matrix).__name__
            v.fail("traffic.rates", f"must be a {n}x{n} matrix (one row per node), got {got} rows")
        out: list[list[float]] = []
        for i, row in enumerate(matrix):
            if not isinstance(row, list) or len(row) != n:
                got = len(row) if isinstance(row, list) else type(row).__name__
                v.fail(f"traffic.rates[{i}]", f"must have {n} entries, got {got}")
            vals = [v.rate(x, f"traffic.rates[{i}][{j}]") for j, x in enumerate(row)]
            if vals[i] != 0.0:
                v.fail(
                    f"traffic.rates[{i}][{i}]",
                    f"= {vals[i]} must be 0 (a node does not send to itself)",
                )
            out.append(vals)
    else:
        out = _flows(v, tbl, ids)
    if not any(x > 0 for row in out for x in row):
        v.fail("traffic", "every rate is zero: there is nothing to ferry")
    return out


def _flows(v: _Validator, tbl: dict[str, Any], ids: list[str]) -> list[list[float]]:
    n = len(ids)
    default = v.rate(tbl.get("default_rate", 0.0), "traffic.default_rate")
    out = [[0.0 if i == j else default for j in range(n)] for i in range(n)]
    flows = tbl.get("flows", [])
    if not isinstance(flows, list) or not all(isinstance(f, dict) for f in flows):
        v.fail("traffic.flows", "must be an array of tables ([[traffic.flows]])")
    for k, flow in enumerate(flows):
        where = f"traffic.flows[{k}]"
        v.keys(flow, _FLOW_KEYS, where)
        src = v.string(flow, "from", f"{where}.from")
        dst = v.string(flow, "to", f"{where}.to")
        rate = v.rate(flow.get("rate"), f"{where}.rate")
        srcs = range(n) if src == "*" else [_node_ref(v, ids, src, f"{where}.from")]
        dsts = range(n) if dst == "*" else [_node_ref(v, ids, dst, f"{where}.to")]
        if src != "*" and src == dst:
            v.fail(where, f"from = to = {src!r}: a node does not send to itself")
        for i in srcs:
            for j in dsts:
                if i != j:
                    out[i][j] = rate
    return out


def _node_ref(v: _Validator, ids: list[str], node_id: str, where: str) -> int:
    if node_id not in ids:
        v.fail(where, f"= {node_id!r} is not a node id ({', '.join(ids)}) nor '*'")
    return ids.index(node_id)


class _Validator:
    """Small helpers that raise ScenarioError with ``source: field ...``."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, msg: str) -> None:
        prefix = f"{self.source}: {where} " if where else f"{self.source}: "
        raise ScenarioError(prefix + msg)

    def keys(self, tbl: dict[str, Any], allowed: set[str], where: str) -> None:
        for key in tbl:
            if key not in allowed:
                name = f"{where}.{key}" if where else key
                self.fail(
                    name, f"is not a known key (expected one of: {', '.join(sorted(allowed))})"
                )

    def table(self, data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
        tbl = data.get(key)
        if not isinstance(tbl, dict):
            self.fail(where, "is missing or not a table" if tbl is None else "must be a table")
        assert isinstance(tbl, dict)
        return tbl

    def string(
        self,
        tbl: dict[str, Any],
        key: str,
        where: str,
        *,
        max_chars: int = limits.MAX_ID_CHARS,
        text: bool = False,
    ) -> str:
        """A non-empty string of printable characters (no control, format, bidi or
        zero-width characters, which would break one-line messages and tables); ``text``
        also allows line breaks and tabs (free text)."""
        val = tbl.get(key)
        if not isinstance(val, str) or not val:
            self.fail(
                where, "is missing" if val is None else f"= {val!r} must be a non-empty string"
            )
        assert isinstance(val, str)
        if len(val) > max_chars:
            self.fail(where, f"= {val[:20]!r}... has {len(val):,} characters (at most {max_chars})")
        bad = next((c for c in val if not c.isprintable() and not (text and c in "\n\t")), None)
        if bad is not None:
            self.fail(
                where,
                f"= {val!r} holds the non-printable character U+{ord(bad):04X} "
                "(no control, format, bidi or zero-width characters)",
            )
        return val

    def number(
        self,
        tbl: dict[str, Any],
        key: str,
        where: str,
        *,
        default: float | None = None,
        positive: bool = False,
        nonneg: bool = False,
        lo: float | None = None,
        hi: float | None = None,
    ) -> float:
        if key not in tbl:
            if default is None:
                self.fail(where, "is missing")
            assert default is not None
            return default
        val = tbl[key]
        if isinstance(val, bool) or not isinstance(val, int | float):
            self.fail(where, f"= {val!r} is not a number")
        x = float(val)
        if not math.isfinite(x):
            self.fail(where, f"= {x} is not finite")
        if positive and x <= 0:
            self.fail(where, f"= {x} must be > 0")
        if nonneg and x < 0:
            self.fail(where, f"= {x} must be >= 0")
        if lo is not None and hi is not None and not lo <= x <= hi:
            self.fail(where, f"= {x} is outside [{lo:g}, {hi:g}]")
        if hi is not None and x > hi:
            self.fail(where, f"= {x:g} is more than {hi:g}, the most mavferry supports")
        return x

    def rate(self, val: Any, where: str) -> float:
        if val is None:
            self.fail(where, "is missing")
        if isinstance(val, bool) or not isinstance(val, int | float):
            self.fail(where, f"= {val!r} is not a number")
        x = float(val)
        if not math.isfinite(x):
            self.fail(where, f"= {x} is not finite")
        if x < 0:
            self.fail(where, f"= {x} is negative")
        if x > limits.MAX_RATE_MSG_S:
            self.fail(
                where,
                f"= {x:g} msg/s is more than {limits.MAX_RATE_MSG_S:g}, the most a flow may have",
            )
        return x


def random_scenario(
    n: int, *, seed: int = 0, span_m: float = 2000.0, speed_m_s: float = 20.0
) -> Scenario:
    """A random scenario of ``n`` nodes in a ``span_m`` square around 41.3 N, 7.75 W.

    Rates are drawn from {0.01, 0.05, 0.15} per source node, like the seed networks.
    Used by the benchmarks for scale tests.
    """
    rng = np.random.default_rng(seed)
    frame = geo.LocalFrame(41.3, -7.75)
    xy = rng.uniform(-span_m / 2, span_m / 2, size=(n, 2))
    lats, lons = frame.to_lat_lon(xy[:, 0], xy[:, 1])
    ids = [_letters(k) for k in range(n)]
    per_src = rng.choice([0.01, 0.05, 0.15], size=n)
    rates = [[0.0 if i == j else float(per_src[i]) for j in range(n)] for i in range(n)]
    nodes = tuple(Node(ids[k], float(lats[k]), float(lons[k])) for k in range(n))
    return Scenario(
        name=f"random{n}-s{seed}",
        uav=Uav(speed_m_s=speed_m_s, altitude_m=40.0),
        nodes=nodes,
        rates=tuple(tuple(r) for r in rates),
        home_lat_deg=nodes[0].lat_deg,
        home_lon_deg=nodes[0].lon_deg,
        source=f"<random n={n} seed={seed}>",
    )


def _letters(k: int) -> str:
    """0 → A, 25 → Z, 26 → AA, ..."""
    s = ""
    k += 1
    while k:
        k, r = divmod(k - 1, 26)
        s = chr(65 + r) + s
    return s


def villages_scenario(
    groups: int = 3, per_group: int = 4, *, seed: int = 0, local: float = 0.05, far: float = 0.0005
) -> Scenario:
    """Local traffic: ``groups`` clusters of ``per_group`` nodes (300 m across) on a 3 km
    circle; rate ``local`` msg/s inside a cluster, ``far`` between clusters."""
    rng = np.random.default_rng(seed)
    frame = geo.LocalFrame(41.3, -7.75)
    xy, owner = [], []
    for g in range(groups):
        ang = 2 * np.pi * g / groups
        centre = 1500.0 * np.array([np.cos(ang), np.sin(ang)])
        for _ in range(per_group):
            xy.append(centre + rng.uniform(-150.0, 150.0, size=2))
            owner.append(g)
    pts = np.array(xy)
    lats, lons = frame.to_lat_lon(pts[:, 0], pts[:, 1])
    n = len(pts)
    ids = [f"{chr(65 + owner[k])}{k % per_group + 1}" for k in range(n)]
    rates = tuple(
        tuple(0.0 if i == j else (local if owner[i] == owner[j] else far) for j in range(n))
        for i in range(n)
    )
    nodes = tuple(Node(ids[k], float(lats[k]), float(lons[k])) for k in range(n))
    return Scenario(
        name=f"villages{groups}x{per_group}-s{seed}",
        uav=Uav(speed_m_s=20.0, altitude_m=40.0),
        nodes=nodes,
        rates=rates,
        home_lat_deg=nodes[0].lat_deg,
        home_lon_deg=nodes[0].lon_deg,
        source=f"<villages {groups}x{per_group} seed={seed}>",
    )


def resolve_scenario(arg: str | Path) -> Scenario:
    """A scenario file, or the name of a bundled one (``network1``): what every command that
    takes a scenario accepts."""
    path = Path(arg)
    text = str(arg)
    if path.exists() or path.suffix or "/" in text:
        return load_scenario(path)
    try:
        return load_scenario(bundled_scenario(text))
    except MavferryError:
        raise MavferryError(
            f"{text}: no such scenario file (nor a bundled scenario); {unknown_scenario_hint(text)}"
        ) from None
