"""Link commands: ``mavferry upload``, ``mavferry download``, ``mavferry clear``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mavferry.cli.common import app, emitted, out_console
from mavferry.cli.options import (
    HeartbeatTimeoutOpt,
    JsonOpt,
    OldTimeoutOpt,
    deprecated,
    either,
    heartbeat_timeout_s,
)

ConnectOpt = Annotated[
    str,
    typer.Option(
        "--connect",
        help="pymavlink connection string of the autopilot, e.g. udpout:127.0.0.1:14550 "
        "(a sitl-stub), tcp:127.0.0.1:5760 (ArduPilot SITL), udpin:0.0.0.0:14550 "
        "(a vehicle or MAVProxy sending to us).",
    ),
]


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
    from mavferry.pipeline import mission_link

    arm_s = (
        either(arm_timeout_s, old_arm_timeout, "--arm-timeout-s", "--arm-timeout", 60.0)
        if start
        else None  # without --start the arming wait is not read (as before the typed result)
    )
    res = mission_link.upload(
        mission_file, connect, heartbeat_timeout_s(timeout_s, old_timeout), start_timeout_s=arm_s
    )
    if emitted(res, as_json):
        return
    started = "; armed, AUTO, mission started" if start else ""
    _say(
        f"uploaded {res.items} items to {res.target[0]}/{res.target[1]} at {connect}, "
        f"verified by download ({res.comparison} comparison){started}"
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
    from mavferry.pipeline import mission_link

    res = mission_link.download(
        output, connect, heartbeat_timeout_s(timeout_s, old_timeout), force=force
    )
    if emitted(res, as_json):
        return
    _say(f"downloaded {res.items} items to {output}")


@app.command("clear")
def clear_cmd(
    connect: ConnectOpt = "udpout:127.0.0.1:14550",
    timeout_s: HeartbeatTimeoutOpt = None,
    old_timeout: OldTimeoutOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Clear the vehicle's mission (MISSION_CLEAR_ALL)."""
    from mavferry.pipeline import mission_link

    res = mission_link.clear(connect, heartbeat_timeout_s(timeout_s, old_timeout))
    if emitted(res, as_json):
        return
    _say(f"cleared the mission at {connect}")


def _say(line: str) -> None:
    """One line on stdout, literally."""
    out_console(False).print(line, markup=False, highlight=False)
