"""Shared fixtures: paths to the bundled scenarios (tests never write into the tree)."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavferry.scenario import Scenario, load_scenario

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
