"""Shared fixtures: paths to the bundled scenarios (tests never write into the tree)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavferry.core.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"


@pytest.fixture(scope="session")
def missions_dir() -> Path:
    return MISSIONS


@pytest.fixture(scope="session")
def network1() -> Scenario:
    return load_scenario(MISSIONS / "network1.toml")


@pytest.fixture(scope="session", params=[1, 2, 3, 4], ids=lambda k: f"network{k}")
def seed_network(request: pytest.FixtureRequest) -> Scenario:
    return load_scenario(MISSIONS / f"network{request.param}.toml")


@pytest.fixture
def start_stub():
    """Start ``python -m sitl_stub`` on a free loopback port; every stub is killed afterwards.

    ``start_stub(speedup=0, home=(lat, lon, alt), extra_args=(...))`` returns a
    :class:`mavferry.link.stub.LocalStub` (``.url`` for the ground side).
    """
    from mavferry.link.stub import LocalStub

    stubs: list[LocalStub] = []

    def start(**kw):
        kw.setdefault("idle_exit_s", 20.0)
        stub = LocalStub(**kw)
        stubs.append(stub)
        return stub.start()

    yield start
    for stub in stubs:
        stub.__exit__(None, None, None)
        assert not stub.alive()
