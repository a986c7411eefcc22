"""``mavferry fly``: drive a vehicle online, the controller choosing the next node at each node."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from mavferry.cli.common import app, emit_json, err_console, out_console, table
from mavferry.cli.simulate import ControllerChoice, KnowledgeChoice
from mavferry.core.scenario import resolve_scenario
from mavferry.dtn.online import Knowledge
from mavferry.pipeline.fly import fly_online


@app.command("fly")
def fly_cmd(
    scenario: Annotated[
        str, typer.Argument(help="Scenario TOML file or bundled name.", show_default=False)
    ],
    controller: Annotated[
        ControllerChoice,
        typer.Option(
            "--controller",
            help="fixed (oracle cycle), replan (re-searched every lap), or a learner's policy.",
        ),
    ] = "fixed",  # type: ignore[assignment]
    knowledge: Annotated[
        KnowledgeChoice,
        typer.Option(
            "--knowledge",
            help="full (true buffers and rates), observed (pick-ups only), beacons (buffer reports).",
        ),
    ] = KnowledgeChoice.full,
    model: Annotated[
        Path | None,
        typer.Option(
            "--model", help="A model saved by `mavferry train --out DIR` (else: trained first)."
        ),
    ] = None,
    connect: Annotated[
        str | None,
        typer.Option(
            help="Autopilot connection string (pymavlink syntax, e.g. tcp:127.0.0.1:5760); default: start a sitl-stub."
        ),
    ] = None,
    speedup: Annotated[
        float,
        typer.Option(
            help="Stub speed-up (simulated s per wall s; 0 = as fast as possible).", min=0, max=1e6
        ),
    ] = 0.0,
    duration_s: Annotated[
        float,
        typer.Option(
            "--duration-s", help="Traffic time flown before RTL (s).", min=1.0, max=7 * 86_400.0
        ),
    ] = 3600.0,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of traffic, beacons and training.", min=0)
    ] = 0,
    beacon_period_s: Annotated[
        float, typer.Option("--beacon-period-s", help="beacons: report period (s).", min=0.001)
    ] = 60.0,
    beacon_delay_s: Annotated[
        float, typer.Option("--beacon-delay-s", help="beacons: report delay (s).", min=0.0)
    ] = 2.0,
    timeout: Annotated[
        float, typer.Option(help="Seconds to wait for the autopilot's heartbeat.", min=0.1)
    ] = 15.0,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
) -> None:
    """Arm, take off, choose and fly each next node online, RTL after --duration-s; report the
    flown AD next to the simulator's prediction for the same seed (exit 1 if the flight fails)."""
    sc = resolve_scenario(scenario)
    know = Knowledge(
        mode=knowledge.value, beacon_period_s=beacon_period_s, beacon_delay_s=beacon_delay_s
    )
    rep = fly_online(
        sc, str(controller.value), know, duration_s=duration_s, seed=seed, model_dir=model,
        connect=connect, speedup=speedup, connect_timeout_s=timeout,
    )  # fmt: skip
    if as_json:
        emit_json(rep.to_json())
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
