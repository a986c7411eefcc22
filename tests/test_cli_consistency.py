"""The command line behaves the same everywhere: every flag has help, --json everywhere,
one meaning per flag name, choices as enums, bundled scenario names, one error style."""

from __future__ import annotations

import json

import pytest
from typer.main import get_command

from mavferry.cli import main
from mavferry.cli.common import app
from mavferry.learners import registry


def commands():
    """Every leaf command as (name, click command), e.g. ("bench learners", ...)."""
    out = []

    def walk(cmd, path):
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                walk(sub, [*path, name])
        else:
            out.append((" ".join(path), cmd))

    walk(get_command(app), [])
    return out


COMMANDS = dict(commands())


def flags(cmd, hidden=False):
    """The option names of ``cmd`` (``--help`` shows them); ``hidden``: the deprecated
    spellings only."""
    return {
        opt
        for p in cmd.params
        if bool(getattr(p, "hidden", False)) == hidden
        for opt in (*p.opts, *p.secondary_opts)
        if opt.startswith("-")
    }


def param(cmd, flag):
    return next(p for p in cmd.params if flag in p.opts)


def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else int(code)), out.out, out.err


def test_every_option_and_argument_has_help():
    missing = [
        f"{name} {p.name}" for name, cmd in COMMANDS.items() for p in cmd.params if not p.help
    ]
    assert missing == []
    assert all(cmd.help for cmd in COMMANDS.values())


def test_json_on_every_command():
    assert [name for name, cmd in COMMANDS.items() if "--json" not in flags(cmd)] == []


def test_one_meaning_per_flag_name():
    with_flag = lambda f: {n for n, c in COMMANDS.items() if f in flags(c)}  # noqa: E731
    assert with_flag("--laps") == {"run", "compile", "bench sorties"}  # laps of the mission
    assert with_flag("--sim-laps") == {
        "train",
        "evaluate",
        "baselines",
        "bench fleet",
        "bench scale",
    }
    assert with_flag("--fly-laps") == {"validate"}
    assert with_flag("--out") == {"train", "run", "sweep", "bench scale"}  # a folder
    assert with_flag("--output") == with_flag("-o") == {"compile", "download"}  # a file
    assert "--algo" not in flags(COMMANDS["bench learners"])  # a list there: --algos
    assert with_flag("--algos") == {"sweep", "bench learners", "bench sb3"}


LINK = {"validate", "fly", "upload", "download", "clear"}


def test_one_name_one_unit_one_default(capsys):
    """Issue 27 item 5: a flag name means one thing, with its unit in the name, and the
    same default wherever the same thing is meant."""
    with_flag = lambda f: {n for n, c in COMMANDS.items() if f in flags(c)}  # noqa: E731
    # give up after S seconds: the heartbeat (15 s wherever an autopilot is reached) or a run
    assert with_flag("--timeout-s") == LINK | {"bench learners", "bench sb3", "bench scale"}
    for name in LINK:
        assert "(default 15)" in param(COMMANDS[name], "--timeout-s").help, name
    # durations carry their unit
    assert with_flag("--duration-s") == {"compile", "fly"}
    assert with_flag("--duration-h") == {"simulate", "bench adaptive", "bench sitl"}
    assert with_flag("--adaptive-duration-h") == {"run"}  # run's comparison, in hours too
    # --uavs is a number of ferries everywhere; bench fleet's list has its own name
    uavs_types = {
        param(COMMANDS[n], "--uavs").type_descriptor.validation_annotation
        for n in with_flag("--uavs")
    }
    assert uavs_types == {int}
    assert with_flag("--fleet-sizes") == {"bench fleet"}
    # one name for a train --out folder
    assert with_flag("--from") == {"compile", "train", "simulate", "fly"}
    # bench commands select scenarios one way: positional SCENARIOS
    benches = {"bench adaptive", "bench fleet", "bench sb3", "bench learners"}
    for name in benches:
        assert COMMANDS[name].params[0].name == "scenarios", name
        assert COMMANDS[name].params[0].param_type_name == "argument", name
    # the old spellings are hidden, not gone
    old = {"--timeout", "--hours", "--load", "--model", "--only", "--networks", "--arm-timeout",
           "--adaptive-hours"}  # fmt: skip
    assert not old & set().union(*(flags(c) for c in COMMANDS.values()))
    assert old <= set().union(*(flags(c, hidden=True) for c in COMMANDS.values()))
    # --laps: the same default in run and compile
    from mavferry.mission.compiler import DEFAULT_LAPS

    assert param(COMMANDS["run"], "--laps").default == DEFAULT_LAPS == 20
    assert "default 20" in param(COMMANDS["compile"], "--laps").help
    # sitl-stub: --speedup means the same (its default, real time, explained), and --json
    from sitl_stub.__main__ import parser

    stub = {a.dest: a for a in parser()._actions}
    assert "json" in stub and "version" in stub
    assert "as fast as possible" in stub["speedup"].help
    assert "as fast as possible" in param(COMMANDS["validate"], "--speedup").help


def test_deprecated_spellings_still_work_with_a_note(capsys):
    code, out, err = run(["simulate", "network1", "--hours", "0.2", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["hours"] == pytest.approx(0.2)
    assert "note: --hours is now --duration-h (the old spelling still works)" in err
    code, _, err = run(["simulate", "network1", "--hours", "1", "--duration-h", "1"], capsys)
    assert code == 2 and "--hours is the old spelling of --duration-h" in err
    code, _, err = run(["clear", "--connect", "udpout:127.0.0.1:9", "--timeout", "0.3"], capsys)
    assert code != 0 and "note: --timeout is now --timeout-s" in err


CHOICES = {
    "--algo": registry.names(),
    "--kinematics": ("constant", "multicopter"),
    "--end": ("rtl", "land"),
    "--engine": ("local", "ray"),
    "--format": ("waypoints", "plan", "geojson", "kml"),
    "--controller": ("fixed", "replan", *registry.names()),
    "--knowledge": ("full", "observed", "beacons"),
}
#: The least each command needs to get as far as parsing its options.
REQUIRED = {
    "evaluate": ["network1", "--route", "A,B,C,D"],
    "baselines": ["network1"],
    "compile": ["network1", "-o", "m.waypoints", "--route", "A,B,C,D"],
    "run": ["network1"],
    "train": ["network1"],
    "validate": ["network1", "m.waypoints"],
    "sweep": ["network1"],
    "simulate": ["network1"],
    "fly": ["network1"],
}


@pytest.mark.parametrize(
    ("name", "flag"),
    [(n, f) for n, c in COMMANDS.items() for f in CHOICES if f in flags(c)],
)
def test_choices_are_enums(name, flag, capsys):
    """A bad choice is a usage error (nothing runs) that lists every valid one."""
    code, out, err = run([*name.split(), *REQUIRED[name], flag, "bogus"], capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert flag in err and all(repr(c) in err for c in CHOICES[flag]), err


#: One bad value per command, found while parsing (so nothing is flown or trained).
BAD_VALUE = {
    "upload": ["upload", "m.waypoints", "--timeout-s", "0"],
    "download": ["download", "-o", "m.waypoints", "--timeout-s", "0"],
    "clear": ["clear", "--timeout-s", "0"],
    "evaluate": ["evaluate", *REQUIRED["evaluate"], "--sim-laps", "1"],
    "baselines": ["baselines", "network1", "--seed", "-1"],
    "compile": ["compile", *REQUIRED["compile"], "--laps", "0"],
    "run": ["run", "network1", "--episodes", "0"],
    "train": ["train", "network1", "--episodes", "0"],
    "validate": ["validate", *REQUIRED["validate"], "--fly-laps", "0"],
    "sweep": ["sweep", "network1", "--workers", "0"],
    "bench env": ["bench", "env", "--steps", "1"],
    "bench learners": ["bench", "learners", "--seed", "-1"],
    "bench sitl": ["bench", "sitl", "--duration-h", "0"],
    "bench link": ["bench", "link", "--items", "1"],
    "bench fleet": ["bench", "fleet", "--sim-laps", "1"],
    "simulate": ["simulate", "network1", "--duration-h", "0"],
    "bench adaptive": ["bench", "adaptive", "--duration-h", "0"],
    "fly": ["fly", "network1", "--duration-s", "0"],
    "bench sorties": ["bench", "sorties", "--laps", "0"],
    "bench sb3": ["bench", "sb3", "--steps", "0"],
    "bench airspace": ["bench", "airspace", "--zones", "0"],
    "bench scale": ["bench", "scale", "--sim-laps", "1"],
    "check": ["check", "m.waypoints", "network1", "--node-radius-m", "-1"],
}


#: Commands without an option that takes a value (only --json).
NO_VALUE = {"scenarios"}


def test_bad_value_table_covers_every_command():
    assert set(BAD_VALUE) == set(COMMANDS) - NO_VALUE


@pytest.mark.parametrize("name", sorted(BAD_VALUE))
def test_bad_value_is_one_line_exit_2(name, capsys):
    """``run --episodes 0`` used to print Typer's box while ``train --episodes 0`` printed
    our one line: now every command prints ``mavferry: error: COMMAND: ...``, exit 2."""
    argv = BAD_VALUE[name]
    code, out, err = run(argv, capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"mavferry: error: {name}: Invalid value for '{argv[-2]}'"), err


def test_unknown_flag_and_command_and_missing_argument(capsys):
    for argv, needle in (
        (["train", "--bogus"], "No such option: --bogus"),
        (["frobnicate"], "No such command 'frobnicate'"),
        (["validate", "network1"], "Missing argument"),
    ):
        code, _, err = run(argv, capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


def test_help_still_exits_0(capsys):
    code, out, _ = run(["run", "--help"], capsys)
    assert code == 0 and "--algo" in out and "td0" in out


def test_bundled_scenario_name_in_every_command_that_takes_one(tmp_path, capsys):
    """evaluate, baselines, compile and validate used to take only a file (train, run and
    sweep took names: their own tests use ``network1``)."""
    takes = {n for n, c in COMMANDS.items() if c.params and c.params[0].name.startswith("scenario")}
    assert takes == {"evaluate", "baselines", "compile", "validate", "train", "run", "sweep",
                     "simulate", "bench adaptive", "fly", "bench sb3", "bench learners",
                     "bench fleet"}  # fmt: skip
    code, out, _ = run(["evaluate", *REQUIRED["evaluate"], "--sim-laps", "10", "--json"], capsys)
    assert code == 0 and json.loads(out)["scenario"] == "network1"
    mission = tmp_path / "m.waypoints"
    code, out, _ = run(["compile", "network1", "-o", str(mission), "--route", "A,B,C,D",
                        "--laps", "3", "--json"], capsys)  # fmt: skip
    assert code == 0 and json.loads(out)["output"] == str(mission)
    # validate reads the bundled scenario and the mission, then refuses before flying
    code, _, err = run(["validate", "network1", str(mission), "--fly-laps", "9"], capsys)
    assert code == 2 and "--fly-laps 9 but the mission flies 3 laps" in err
    code, out, _ = run(["baselines", "network1", "--sim-laps", "10", "--json"], capsys)
    assert code == 0 and json.loads(out)["scenario"] == "network1"


def test_scenarios_lists_every_bundled_one(capsys):
    """``mavferry scenarios``: every missions/*.toml, one line each, and each name works as
    a SCENARIO argument (issue 27 item 4: seven of eleven were listed nowhere)."""
    from mavferry.core.io import MISSIONS_DIR
    from mavferry.core.scenario import resolve_scenario

    on_disk = sorted(p.stem for p in MISSIONS_DIR.glob("*.toml"))
    code, out, _ = run(["scenarios", "--json"], capsys)
    rows = json.loads(out)["scenarios"]
    assert code == 0 and [r["name"] for r in rows] == on_disk and len(on_disk) >= 12
    for r in rows:
        sc = resolve_scenario(r["name"])
        assert (sc.n, sc.uav.speed_m_s, sc.traffic.model) == (
            r["nodes"], r["speed_m_s"], r["traffic_model"])  # fmt: skip
    quad = next(r for r in rows if r["name"] == "network1-quad")
    assert quad["battery_mah"] == 5000 and quad["description"]
    code, out, _ = run(["scenarios"], capsys)
    lines = [ln for ln in out.splitlines() if any(f"│ {n} " in ln for n in on_disk)]
    assert code == 0 and len(lines) == len(on_disk)  # one line each


def test_misspelt_scenario_lists_what_exists(capsys):
    code, out, err = run(["baselines", "netwrk1"], capsys)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert "netwrk1: no such scenario file" in err and "did you mean network1" in err
    assert "network2-onoff" in err and "`mavferry scenarios`" in err
    code, _, err = run(["run", "zzz"], capsys)
    assert code == 2 and "did you mean" not in err and "bundled: " in err and " network1," in err


def test_version(capsys):
    import tomllib
    from pathlib import Path

    import mavferry
    from sitl_stub.__main__ import main as stub_main

    project = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())
    assert mavferry.__version__ == project["project"]["version"]
    code, out, _ = run(["--version"], capsys)
    assert code == 0 and out.strip() == f"mavferry {mavferry.__version__}"
    with pytest.raises(SystemExit) as exc:
        stub_main(["--version"])
    assert exc.value.code == 0 and mavferry.__version__ in capsys.readouterr().out
