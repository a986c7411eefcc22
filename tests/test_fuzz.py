"""The fuzz corpus of issue 25, kept as seeded generators (not files).

Each case mutates a bundled scenario or a compiled mission (values at the edges of
float64, hostile strings with rich markup, control and bidi characters, byte-order
marks, shared doJumpIds, repeat-forever and nested DO_JUMPs, odd frames and flags) and
holds the loader and the pre-flight checks to the project's promise: **one
MavferryError line naming the file, or an input that works**, within bounded time;
never a traceback, a hang or a non-finite figure.

- The default run tries :data:`DEFAULT_CASES` of each family (fixed seeds, ~2 s).
- ``MAVFERRY_FUZZ_BUDGET=SECONDS pytest -m fuzz`` runs the marked test for that many
  seconds per family on fresh seeds (``MAVFERRY_FUZZ_SEED`` sets the first one). The
  marker alone does not: CI runs every marker, so the big budget is skipped unless the
  variable is set. A failing case prints its family, seed and input.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from mavferry.cli import common
from mavferry.core.errors import MavferryError
from mavferry.core.route import Route
from mavferry.core.scenario import load_scenario
from mavferry.dtn.metrics import analytic_ad
from mavferry.mission.checks import MAX_PLANNED_ITEMS, check_flyable
from mavferry.mission.compiler import compile_mission
from mavferry.mission.formats import dumps, read_mission
from mavferry.mission.interpret import execute
from mavferry.mission.items import mavlink

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = [
    (ROOT / "missions" / f"{name}.toml").read_text()
    for name in ("network1", "network1-onoff", "network1-schedule", "network2")
]
DEFAULT_CASES = 60
#: Wall time one case may take (generous: the machine is shared).
CASE_S = 5.0

NUMBERS = ["0", "-0.0", "1e-300", "5e-324", "1e308", "-1e308", "-1", "1", "0.5", "3600.1",
           "100.0001", "1e6", "nan", "inf", "-inf", "32768", "-2", "1.5"]  # fmt: skip
STRINGS = ["[/]", "[/bold]", "[white on white]B[/]", ":smile:", "A;B", "A,B", "*", " A",
           "A\\u202e", "A\\u200b", "A\\nB", "", "x" * 70, "\\ufeffA"]  # fmt: skip


def mutate_scenario(rng: random.Random) -> bytes:
    """One hostile variant of a bundled scenario: 1-3 number or string replacements, maybe an
    unknown key, maybe a byte-order mark."""
    lines = rng.choice(SCENARIOS).splitlines()
    for _ in range(rng.randint(1, 3)):
        k = rng.randrange(len(lines))
        key, eq, value = lines[k].partition(" = ")
        if not eq:
            continue
        if value.lstrip().startswith('"'):
            lines[k] = f'{key} = "{rng.choice(STRINGS)}"'
        else:
            lines[k] = f"{key} = {rng.choice(NUMBERS)}"
    if rng.random() < 0.1:
        lines.insert(rng.randrange(len(lines)), "bogus_key = 1")
    text = "\n".join(lines) + "\n"
    return (b"\xef\xbb\xbf" if rng.random() < 0.1 else b"") + text.encode()


def check_scenario_case(path: Path, data: bytes) -> None:
    path.write_bytes(data)
    try:
        sc = load_scenario(path)
    except MavferryError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.startswith(str(path)), msg
        return
    route = Route(sc.ids)
    ad = analytic_ad(sc, route)
    assert math.isfinite(ad) and ad > 0, ad
    assert sc.traffic.mean_factors(sc.n).sum() > 0
    # the ids are usable where the CLI takes them (a route, a fleet's routes) ...
    assert Route.parse(",".join(sc.ids)).nodes == sc.ids
    assert not any(set(i) & set(",;") for i in sc.ids)
    # ... and print as they are (no rich markup, no emoji codes)
    with common.console.capture() as cap:
        common.console.print(common.table(sc.name, ["node"], [[i] for i in sc.ids]))
    shown = cap.get()
    assert all(i in shown for i in sc.ids) and sc.name in shown, shown


_COMPILED: dict[str, str] = {}


def compiled(ext: str) -> str:
    if not _COMPILED:
        sc = load_scenario(ROOT / "missions" / "network1.toml")
        cm = compile_mission(sc, Route.parse("A,B,C,D"), laps=3)
        _COMPILED.update(waypoints=dumps(cm, "waypoints"), plan=dumps(cm, "plan"))
    return _COMPILED[ext]


def mutate_waypoints(rng: random.Random) -> str:
    header, *rows = compiled("waypoints").splitlines()
    cells = [row.split("\t") for row in rows]
    for _ in range(rng.randint(1, 3)):
        row = rng.randrange(len(cells))
        col = rng.randrange(12)
        if col in (0, 3):
            cells[row][col] = str(rng.choice([0, 1, 16, 177, 20, 9999, -1, len(cells) + 5]))
        elif col in (1, 2, 11):
            cells[row][col] = str(rng.choice([0, 1, 2, 3, 5, 10, 6, 99]))
        else:
            cells[row][col] = rng.choice(NUMBERS)
    if rng.random() < 0.2:  # a nested jump around the whole lap
        jump = list(cells[-2])
        jump[4], jump[5] = "1", rng.choice(["-1", "32767", "3"])
        cells.insert(len(cells) - 1, jump)
        cells = [[str(seq), *c[1:]] for seq, c in enumerate(cells)]
    return "\n".join([header] + ["\t".join(c) for c in cells]) + "\n"


def mutate_plan(rng: random.Random) -> str:
    data = json.loads(compiled("plan"))
    items = data["mission"]["items"]
    for _ in range(rng.randint(1, 3)):
        it = rng.choice(items)
        what = rng.randrange(5)
        if what == 0:
            it["doJumpId"] = rng.choice([it["doJumpId"], 1, 3, 99, -1, 0])
        elif what == 1:
            it["params"][rng.randrange(7)] = rng.choice([None, 0, -1, 1e308, 5e-324, 32767, 3])
        elif what == 2:
            it["frame"] = rng.choice([0, 2, 3, 6, 10, 99])
        elif what == 3:
            it["autoContinue"] = rng.choice([True, False, 5, "yes"])
        else:
            it["command"] = rng.choice([16, 177, 20, 22, 0, 65535])
    return json.dumps(data)


def check_mission_case(path: Path, text: str) -> None:
    path.write_text(text)
    try:
        mission = read_mission(path)
        check_flyable(mission, where=str(path))
    except MavferryError as exc:
        msg = str(exc)
        assert "\n" not in msg and str(path) in msg, msg
        return
    # accepted: what validate would plan is what the file says, computed independently
    assert len(execute(mission, max_items=MAX_PLANNED_ITEMS)) < MAX_PLANNED_ITEMS
    for it in mission.items[1:]:
        if it.command == mavlink.MAV_CMD_DO_JUMP:
            assert it.param2 != -1, "a repeat-forever DO_JUMP passed the checks"
        if it.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_TAKEOFF):
            assert it.frame in (3, 6) and 0 < it.alt_m <= 10_000, it
    if path.suffix == ".plan":  # each DO_JUMP goes to the one item with that doJumpId
        raw = json.loads(text)["mission"]["items"]
        ids = [r.get("doJumpId") for r in raw]
        for seq, it in enumerate(mission.items[1:], start=1):
            if it.command == mavlink.MAV_CMD_DO_JUMP:
                jid = raw[seq - 1]["params"][0]
                assert ids.count(jid) == 1, f"DO_JUMP to doJumpId {jid}, held by {ids.count(jid)}"
                assert int(it.param1) == ids.index(jid) + 1


Family = tuple[str, Callable[[random.Random], object], Callable[[Path, object], None]]
FAMILIES: list[Family] = [
    ("scenario", mutate_scenario, lambda p, d: check_scenario_case(p / "s.toml", d)),  # type: ignore[arg-type]
    ("waypoints", mutate_waypoints, lambda p, d: check_mission_case(p / "m.waypoints", d)),  # type: ignore[arg-type]
    ("plan", mutate_plan, lambda p, d: check_mission_case(p / "m.plan", d)),  # type: ignore[arg-type]
]


def run_case(family: Family, seed: int, tmp: Path) -> None:
    name, make, check = family
    data = make(random.Random(f"{name}-{seed}"))
    t0 = time.monotonic()
    try:
        check(tmp, data)
    except AssertionError as exc:
        raise AssertionError(f"fuzz {name} seed {seed}: {exc}\ninput: {data!r:.2000}") from None
    took = time.monotonic() - t0
    assert took < CASE_S, f"fuzz {name} seed {seed} took {took:.1f} s\ninput: {data!r:.2000}"


@pytest.mark.parametrize("family", FAMILIES, ids=[f[0] for f in FAMILIES])
def test_fuzz_small_budget(family, tmp_path):
    for seed in range(DEFAULT_CASES):
        run_case(family, seed, tmp_path)


@pytest.mark.fuzz
@pytest.mark.skipif(
    not os.environ.get("MAVFERRY_FUZZ_BUDGET"),
    reason="the large fuzz budget runs only with MAVFERRY_FUZZ_BUDGET=SECONDS set",
)
@pytest.mark.parametrize("family", FAMILIES, ids=[f[0] for f in FAMILIES])
def test_fuzz_large_budget(family, tmp_path):
    budget = float(os.environ["MAVFERRY_FUZZ_BUDGET"])
    seed = int(os.environ.get("MAVFERRY_FUZZ_SEED", str(DEFAULT_CASES)))
    deadline = time.monotonic() + budget
    first = seed
    while time.monotonic() < deadline:
        run_case(family, seed, tmp_path)
        seed += 1
    print(f"fuzz {family[0]}: {seed - first} cases, seeds {first}..{seed - 1}")
