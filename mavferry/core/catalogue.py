"""The bundled scenarios (``missions/*.toml``), one line each: what ``mavferry scenarios``
lists, so that a newcomer finds network1-quad or network2-onoff without reading the tree."""

from __future__ import annotations

import tomllib
from dataclasses import asdict, dataclass

from mavferry.core.io import MISSIONS_DIR, bundled_names
from mavferry.core.scenario import load_scenario


@dataclass(frozen=True)
class BundledScenario:
    """One bundled scenario, summarised."""

    name: str
    """What every SCENARIO argument accepts (``network1``)."""
    file: str
    nodes: int
    speed_m_s: float
    traffic_model: str
    """``poisson``, ``onoff``, ``schedule`` (:mod:`mavferry.dtn.traffic`)."""
    outages: int
    battery_mah: float | None
    """The ``[vehicle]`` pack; None: the scenario declares none."""
    uavs: int
    description: str

    @property
    def summary(self) -> str:
        """The description's first sentence, at most 72 characters: one line in a table."""
        first = self.description.split(". ")[0].split(" (issue")[0].rstrip(".")
        return first if len(first) <= 72 else first[:71] + "…"


def bundled_scenarios() -> list[BundledScenario]:
    """Every bundled scenario, by name (each one loaded, so a broken file says so)."""
    out = []
    for name in bundled_names():
        path = MISSIONS_DIR / f"{name}.toml"
        sc = load_scenario(path)
        with path.open("rb") as fh:
            description = str(tomllib.load(fh).get("description", ""))
        out.append(
            BundledScenario(
                name=name,
                file=str(path),
                nodes=sc.n,
                speed_m_s=sc.uav.speed_m_s,
                traffic_model=sc.traffic.model,
                outages=len(sc.traffic.outages),
                battery_mah=sc.vehicle.battery_mah,
                uavs=sc.uavs,
                description=description,
            )
        )
    return out


@dataclass(frozen=True)
class Catalogue:
    """``mavferry scenarios``: every bundled scenario."""

    scenarios: tuple[BundledScenario, ...]

    def to_json(self) -> dict[str, object]:
        return asdict(self)
