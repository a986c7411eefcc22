"""``mavferry fly``: drive a vehicle online, the controller choosing the next node at each node."""

from __future__ import annotations

from typing import Annotated

import typer

from mavferry.cli.common import app, emitted, err_console, out_console, table
from mavferry.cli.options import (
    FlightConnectOpt,
    HeartbeatTimeoutOpt,
    JsonOpt,
    KinematicsChoice,
    OldTimeoutOpt,
    StubSpeedupOpt,
    either,
    heartbeat_timeout_s,
)
from mavferry.cli.simulate import (
    BeaconDelayOpt,
    BeaconPeriodOpt,
    ControllerOpt,
    KnowledgeChoice,
    KnowledgeOpt,
    ModelOpt,
    OldModelOpt,
    OnlineSeedOpt,
    ScenarioNameArg,
)
from mavferry.core.scenario import resolve_scenario
from mavferry.core.vehicle import check_kinematics
from mavferry.dtn.online import Knowledge
from mavferry.pipeline.fly import fly_online
from mavferry.pipeline.validate import FlyOptions


@app.command("fly")
def fly_cmd(
    scenario: ScenarioNameArg,
    controller: ControllerOpt = "fixed",  # type: ignore[assignment]
    knowledge: KnowledgeOpt = KnowledgeChoice.full,
    model: ModelOpt = None,
    old_model: OldModelOpt = None,
    connect: FlightConnectOpt = None,
    speedup: StubSpeedupOpt = 0.0,
    duration_s: Annotated[
        float,
        typer.Option(
            "--duration-s", help="Traffic time flown before RTL (s).", min=1.0, max=7 * 86_400.0
        ),
    ] = 3600.0,
    seed: OnlineSeedOpt = 0,
    beacon_period_s: BeaconPeriodOpt = 60.0,
    beacon_delay_s: BeaconDelayOpt = 2.0,
    kinematics: Annotated[
        KinematicsChoice | None,
        typer.Option(
            "--kinematics",
            help="Timing model of the prediction (and of a stub started here), every leg from a "
            "stop to a stop: constant (default on the stub) or multicopter (default with --connect).",
            show_default=False,
        ),
    ] = None,
    timeout_s: HeartbeatTimeoutOpt = None,
    old_timeout: OldTimeoutOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Arm, take off, choose and fly each next node online, RTL after --duration-s; report the
    flown AD next to the simulator's prediction for the same seed (exit 1 if the flight fails)."""
    timeout = heartbeat_timeout_s(timeout_s, old_timeout)
    model = either(model, old_model, "--from", "--model", None)
    sc = resolve_scenario(scenario)
    default = "constant" if connect is None else "multicopter"
    kin = check_kinematics(kinematics.value if kinematics is not None else default)
    know = Knowledge(
        mode=knowledge.value, beacon_period_s=beacon_period_s, beacon_delay_s=beacon_delay_s
    )
    rep = fly_online(
        sc, str(controller.value), know, FlyOptions(connect, speedup, seed, timeout_s=timeout),
        duration_s=duration_s, model_dir=model, kinematics=kin,
    )  # fmt: skip
    if emitted(rep, as_json):
        return
    f, p = rep.flown, rep.predicted
    cells = [["flown", f"{f.ad_s:.2f} ± {f.ad_ci95_s:.2f}", f"{100 * f.delivery_ratio:.2f}%", f.lost],
             ["predicted", f"{p.ad_s:.2f} ± {p.ad_ci95_s:.2f}", f"{100 * p.delivery_ratio:.2f}%", p.lost]]  # fmt: skip
    out_console(as_json).print(
        table(
            f"{sc.name}: {rep.controller} with {know.mode} knowledge flown online on {rep.autopilot}, "
            f"{rep.legs} legs, {duration_s:g} s",
            ["", "AD s (±95%)", "delivered", "undelivered"],
            cells,
        )
    )
    err_console.print(
        f"flown vs predicted {100 * rep.error:+.2f} %; wall time {rep.wall_s:.1f} s; RTL sent"
    )
