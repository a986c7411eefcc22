"""Link commands: ``mavferry upload``, ``mavferry download``, ``mavferry clear``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mavferry.cli.common import app, check_new_file, emit_json, out_console
from mavferry.cli.options import (
    HeartbeatTimeoutOpt,
    OldTimeoutOpt,
    deprecated,
    either,
    heartbeat_timeout_s,
)
from mavferry.link.driver import VehicleLink

ConnectOpt = Annotated[
    str,
    typer.Option(
        "--connect",
        help="pymavlink connection string of the autopilot, e.g. udpout:127.0.0.1:14550 "
        "(a sitl-stub), tcp:127.0.0.1:5760 (ArduPilot SITL), udpin:0.0.0.0:14550 "
        "(a vehicle or MAVProxy sending to us).",
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]


@app.command("upload")
def upload_cmd(
    mission_file: Annotated[
        Path, typer.Argument(help="Mission file (.waypoints or .plan).", show_default=False)
    ],
    connect: ConnectOpt = "udpout:127.0.0.1:14550",
    start: Annotated[
        bool, typer.Option("--start", help="Then arm (in GUIDED), switch to AUTO and start.")
    ] = False,
    timeout_s: HeartbeatTimeoutOpt = None,
    old_timeout: OldTimeoutOpt = None,
    arm_timeout_s: Annotated[
        float | None,
        typer.Option(
            "--arm-timeout-s", help="Seconds to keep retrying to arm (default 60).", min=0.0
        ),
    ] = None,
    old_arm_timeout: Annotated[
        float | None, deprecated("--arm-timeout", "--arm-timeout-s", min=0.0)
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Upload a mission, download it again to verify, optionally start it."""
    from mavferry.mission.formats import read_mission
    from mavferry.pipeline.validate import still_holds

    mission = read_mission(mission_file)
    with VehicleLink.connect(connect, heartbeat_timeout_s(timeout_s, old_timeout)) as link:
        link.upload(mission)
        link.verify(mission)
        if start:
            link.arm_and_start(
                either(arm_timeout_s, old_arm_timeout, "--arm-timeout-s", "--arm-timeout", 60.0)
            )
            still_holds(link, mission, "after the start")  # no second station in between
        target, kind = link.target, link.kind
    result = {
        "file": str(mission_file),
        "items": len(mission),
        "sysid": target[0],
        "compid": target[1],
        "verified": True,
        "comparison": kind,
        "started": start,
    }
    if as_json:
        emit_json(result)
    else:
        started = "; armed, AUTO, mission started" if start else ""
        out_console(False).print(
            f"uploaded {len(mission)} items to {target[0]}/{target[1]} at {connect}, "
            f"verified by download ({kind} comparison){started}",
            markup=False,
            highlight=False,
        )


@app.command("download")
def download_cmd(
    output: Annotated[
        Path,
        typer.Option(
            "-o", "--output", help="File to write (.waypoints or .plan).", show_default=False
        ),
    ],
    connect: ConnectOpt = "udpout:127.0.0.1:14550",
    timeout_s: HeartbeatTimeoutOpt = None,
    old_timeout: OldTimeoutOpt = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite OUTPUT.")] = False,
    as_json: JsonOpt = False,
) -> None:
    """Download the vehicle's mission into a file (seq 0 is the vehicle's home)."""
    from mavferry.mission.formats import format_for, write_mission

    kind = format_for(output)  # bad extension: fail before touching the vehicle
    check_new_file(output, force)
    with VehicleLink.connect(connect, heartbeat_timeout_s(timeout_s, old_timeout)) as link:
        mission = link.download()
        target = link.target
    write_mission(mission, output, force=True)
    if as_json:
        emit_json(
            {"output": str(output), "format": kind, "items": len(mission),
             "sysid": target[0], "compid": target[1]}
        )  # fmt: skip
        return
    out_console(False).print(
        f"downloaded {len(mission)} items to {output}", markup=False, highlight=False
    )


@app.command("clear")
def clear_cmd(
    connect: ConnectOpt = "udpout:127.0.0.1:14550",
    timeout_s: HeartbeatTimeoutOpt = None,
    old_timeout: OldTimeoutOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Clear the vehicle's mission (MISSION_CLEAR_ALL)."""
    with VehicleLink.connect(connect, heartbeat_timeout_s(timeout_s, old_timeout)) as link:
        link.clear()
        target = link.target
    if as_json:
        emit_json({"cleared": True, "connect": connect, "sysid": target[0], "compid": target[1]})
        return
    out_console(False).print(f"cleared the mission at {connect}", markup=False, highlight=False)
