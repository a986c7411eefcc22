"""Nothing escapes its folder (issue 15): the scenario's name cannot lead ``run`` out of
``runs/``, and no writer follows a symbolic link unless ``--force``."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavferry.cli import main
from mavferry.core.errors import MavferryError
from mavferry.core.io import check_new_file, path_inside, safe_folder_name
from mavferry.core.route import Route
from mavferry.mission.compiler import compile_mission
from mavferry.mission.formats import MissionFileError, write_mission

ROOT = Path(__file__).resolve().parent.parent
NETWORK1 = (ROOT / "missions" / "network1.toml").read_text()


@pytest.mark.parametrize(
    ("name", "folder"),
    [
        ("network1", "network1"),
        ("../../escaped", "_.._escaped"),
        ("/tmp/abs_escape", "_tmp_abs_escape"),
        ("..", "scenario"),
        (".hidden", "hidden"),
        ("a/b\\c d", "a_b_c_d"),
        ("Ĉu ĉi tio?", "_u_i_tio_"),
        ("x" * 200, "x" * 64),
    ],
)
def test_safe_folder_name(name, folder):
    assert safe_folder_name(name) == folder
    assert "/" not in folder and not folder.startswith(".")


@pytest.mark.parametrize("name", ["../../escaped", "/tmp/abs_escape", "..", "a/../../b"])
def test_run_default_folder_stays_in_runs(tmp_path, monkeypatch, capsys, name):
    """The CLI's default output folder for a hostile scenario name is one folder in runs/."""
    import mavferry.pipeline.run as pipeline_run

    seen: list[Path] = []

    def fake_run(sc, out, *args, **kw):
        seen.append(out)
        raise MavferryError("stop here")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(pipeline_run, "run", fake_run)
    scenario = tmp_path / "s.toml"
    scenario.write_text(NETWORK1.replace('name = "network1"', f'name = "{name}"'))
    with pytest.raises(SystemExit):
        main(["run", str(scenario)])
    assert "stop here" in capsys.readouterr().err
    (out,) = seen
    assert out.parent == Path("runs") and len(out.parts) == 2
    assert (tmp_path / out).resolve().is_relative_to(tmp_path / "runs")


def test_path_inside_refuses_a_symlink_out(tmp_path):
    root = tmp_path / "runs"
    root.mkdir()
    (root / "evil").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(MavferryError, match="resolves outside the output folder"):
        path_inside(root, "evil")
    assert path_inside(root, "fine") == root / "fine"


def test_compile_through_a_dangling_symlink_is_refused(tmp_path, capsys):
    target = tmp_path / "created-by-the-link.waypoints"
    link = tmp_path / "m.waypoints"
    link.symlink_to(target)
    argv = ["compile", str(ROOT / "missions" / "network1.toml"), "--route", "A,B,C,D",
            "--laps", "3", "-o", str(link)]  # fmt: skip
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "is a symbolic link" in err and err.count("\n") == 1
    assert not target.exists()
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--force"])
    assert exc.value.code in (0, None) and target.exists()


def test_writers_refuse_symlinks_unless_forced(tmp_path, network1):
    cm = compile_mission(network1, Route.parse("A,B,C,D"), laps=3)
    kept = tmp_path / "user-file.txt"
    kept.write_text("mine")
    link = tmp_path / "m.plan"
    link.symlink_to(kept)
    with pytest.raises(MissionFileError, match="is a symbolic link"):
        write_mission(cm, link)
    assert kept.read_text() == "mine"
    with pytest.raises(MavferryError, match="is a symbolic link"):
        check_new_file(link, force=False)
    check_new_file(link, force=True)
    dangling = tmp_path / "d.waypoints"
    dangling.symlink_to(tmp_path / "nowhere" / "x")
    with pytest.raises(MissionFileError, match="is a symbolic link"):
        write_mission(cm, dangling)
