"""User text printed through rich is literal (issue 25 item 1).

A node id or a scenario name holding rich markup (``[/]``, ``[/bold]``,
``[white on white]B[/]``) or an emoji code (``:smile:``) used to crash
(``MarkupError``) or hide a node in the tables. The two consoles of
``mavferry.cli.common`` print every string literally; these tests drive the
commands that print user text (``evaluate``, ``compile``, ``baselines``' spinner
and tables) with such names and look for the names, unchanged, in the output.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from mavferry.cli import common, main

ROOT = Path(__file__).resolve().parent.parent
BASE = (ROOT / "missions" / "network1.toml").read_text()

#: Node ids that are rich markup or emoji codes (A..D of network1 replaced).
HOSTILE = {"A": "[/]", "B": "[white on white]B[/]", "C": ":smile:", "D": "[bold]D"}


def hostile_scenario(tmp_path: Path) -> Path:
    text = BASE.replace('name = "network1"', 'name = "[/bold]net"', 1)
    for old, new in HOSTILE.items():
        text = text.replace(f'"{old}"', f'"{new}"')
    path = tmp_path / "[red]s.toml"
    path.write_text(text)
    return path


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    cap = capsys.readouterr()
    return int(exc.value.code or 0), cap.out, cap.err


def test_consoles_print_strings_literally(capsys):
    for con in (common.console, common.err_console):
        con.print("[/] [white on white]B[/] :smile:")
        con.print(common.table("[/bold]t", ["[/]", "x"], [["[white on white]B[/]", 1.0]]))
    cap = capsys.readouterr()
    for stream in (cap.out, cap.err):
        assert "[/] [white on white]B[/] :smile:" in stream
        assert "[/bold]t" in stream and "[white on white]B[/]" in stream
    with common.status("[/]"):  # rich's spinner parses strings unless given Text
        pass


def test_evaluate_prints_markup_ids_literally(tmp_path, capsys):
    path = hostile_scenario(tmp_path)
    route = ",".join(HOSTILE.values())
    code, out, err = run(["evaluate", str(path), "--route", route, "--sim-laps", "10"], capsys)
    assert code == 0, err
    assert "[/bold]net" in out
    assert route in out.replace(" ", "") or all(v in out for v in HOSTILE.values())


def test_compile_prints_markup_ids_and_file_name_literally(tmp_path, capsys):
    path = hostile_scenario(tmp_path)
    mission = tmp_path / "[red]m[x].waypoints"
    route = ",".join(HOSTILE.values())
    code, out, err = run(["compile", str(path), "--route", route, "-o", str(mission)], capsys)
    assert code == 0, err
    assert mission.is_file()
    assert "[red]m[x].waypoints" in out + err
    assert "[white on white]B[/]" in out + err


def test_a_bad_file_name_with_markup_is_one_line(tmp_path, capsys):
    code, _, err = run(["evaluate", str(tmp_path / "[/]missing.toml"), "--route", "A,B"], capsys)
    assert code == 2
    assert "[/]missing.toml" in err and err.count("\n") == 1
