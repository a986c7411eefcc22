"""A bug in the stub's flight model ends the flight and reaches the user with its traceback
(it used to be logged, survived, the log deleted, and validate said "went silent")."""

from __future__ import annotations

import pytest

from mavferry.cli import main
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.mission.compiler import compile_mission
from mavferry.mission.formats import write_mission
from mavferry.pipeline.validate import FlyOptions, validate_mission

# Loaded by every Python started with this folder on PYTHONPATH (LocalStub passes it on):
# the third waypoint the stub completes raises inside its flight model.
PLANT = """
import sitl_stub.vehicle as v

_orig = v.Vehicle._complete_item
_count = [0]


def _complete_item(self):
    _count[0] += 1
    if _count[0] == 3:
        raise RuntimeError("planted flight-model bug")
    return _orig(self)


v.Vehicle._complete_item = _complete_item
"""


@pytest.fixture
def planted_bug(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(PLANT)
    monkeypatch.setenv("PYTHONPATH", str(site))


def test_validate_reports_the_stub_traceback(network1, planted_bug):
    cm = compile_mission(network1, Route.parse("A,B,C,D"), laps=4)
    with pytest.raises(MavferryError) as exc:
        validate_mission(network1, cm.mission, FlyOptions(idle_timeout_s=2.0, wall_timeout_s=20.0))
    msg = str(exc.value)
    assert exc.value.exit_code == 1
    assert "went silent" not in msg
    assert "sitl-stub: crashed" in msg and "Traceback" in msg
    assert "RuntimeError: planted flight-model bug" in msg and "_complete_item" in msg


@pytest.mark.slow  # the ground side notices after validate's 15 s of silence
def test_validate_cli_shows_it(missions_dir, network1, planted_bug, tmp_path, capsys):
    path = tmp_path / "m.waypoints"
    write_mission(compile_mission(network1, Route.parse("A,B,C,D"), laps=4).mission, path)
    with pytest.raises(SystemExit) as exc:
        main(["validate", str(missions_dir / "network1.toml"), str(path)])
    err = capsys.readouterr().err
    assert exc.value.code == 1
    assert "RuntimeError: planted flight-model bug" in err and "went silent" not in err
