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


def flags(cmd):
    return {opt for p in cmd.params for opt in (*p.opts, *p.secondary_opts) if opt.startswith("-")}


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
    "upload": ["upload", "m.waypoints", "--timeout", "0"],
    "download": ["download", "-o", "m.waypoints", "--timeout", "0"],
    "clear": ["clear", "--timeout", "0"],
    "evaluate": ["evaluate", *REQUIRED["evaluate"], "--sim-laps", "1"],
    "baselines": ["baselines", "network1", "--seed", "-1"],
    "compile": ["compile", *REQUIRED["compile"], "--laps", "0"],
    "run": ["run", "network1", "--episodes", "0"],
    "train": ["train", "network1", "--episodes", "0"],
    "validate": ["validate", *REQUIRED["validate"], "--fly-laps", "0"],
    "sweep": ["sweep", "network1", "--workers", "0"],
    "bench env": ["bench", "env", "--steps", "1"],
    "bench learners": ["bench", "learners", "--seed", "-1"],
    "bench sitl": ["bench", "sitl", "--hours", "0"],
    "bench link": ["bench", "link", "--items", "1"],
    "bench fleet": ["bench", "fleet", "--sim-laps", "1"],
    "simulate": ["simulate", "network1", "--hours", "0"],
    "bench adaptive": ["bench", "adaptive", "--hours", "0"],
    "fly": ["fly", "network1", "--duration-s", "0"],
    "bench sorties": ["bench", "sorties", "--laps", "0"],
    "bench sb3": ["bench", "sb3", "--steps", "0"],
    "bench airspace": ["bench", "airspace", "--zones", "0"],
    "bench scale": ["bench", "scale", "--sim-laps", "1"],
    "check": ["check", "m.waypoints", "network1", "--node-radius-m", "-1"],
}


def test_bad_value_table_covers_every_command():
    assert set(BAD_VALUE) == set(COMMANDS)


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
                     "simulate", "bench adaptive", "fly"}  # fmt: skip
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
