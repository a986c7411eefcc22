"""``mavferry simulate``: fly a controller online on traffic nobody knows in advance (issue 18)."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from mavferry.cli.common import app, emitted, out_console, table
from mavferry.cli.options import EpisodesOpt, JsonOpt, deprecated, either
from mavferry.core.errors import MavferryError
from mavferry.core.scenario import resolve_scenario
from mavferry.dtn.online import Knowledge
from mavferry.pipeline.simulate import CONTROLLERS, ONLINE_EPISODES, simulate

ControllerChoice = StrEnum("ControllerChoice", {c: c for c in CONTROLLERS})  # type: ignore[misc]


class KnowledgeChoice(StrEnum):
    """What the ferry knows in flight (mavferry.dtn.online)."""

    full = "full"
    observed = "observed"
    beacons = "beacons"


ScenarioNameArg = Annotated[
    str, typer.Argument(help="Scenario TOML file or bundled name.", show_default=False)
]
ControllerOpt = Annotated[
    ControllerChoice,
    typer.Option(
        "--controller",
        help="fixed (oracle cycle), replan (re-searched every lap), rollout (the cycle improved "
        "by rollout, issue 26), or a learner's policy.",
    ),
]
KnowledgeOpt = Annotated[
    KnowledgeChoice,
    typer.Option(
        "--knowledge",
        help="full (true buffers and rates), observed (pick-ups only), beacons (buffer reports).",
    ),
]
OnlineSeedOpt = Annotated[
    int, typer.Option("--seed", help="Seed of traffic, beacons and training.", min=0)
]
ModelOpt = Annotated[
    Path | None,
    typer.Option(
        "--from", help="A `mavferry train --out` folder: fly its model (else: trained first)."
    ),
]
OldModelOpt = Annotated[Path | None, deprecated("--model", "--from")]
BeaconPeriodOpt = Annotated[
    float, typer.Option("--beacon-period-s", help="beacons: report period (s).", min=0.001)
]
BeaconDelayOpt = Annotated[
    float, typer.Option("--beacon-delay-s", help="beacons: report delay (s).", min=0.0)
]


@app.command("simulate")
def simulate_cmd(
    scenario: ScenarioNameArg,
    controller: ControllerOpt = "fixed",  # type: ignore[assignment]
    knowledge: KnowledgeOpt = KnowledgeChoice.full,
    duration_h: Annotated[
        float | None,
        typer.Option("--duration-h", help="Simulated flight (h; default 10).", min=0.01),
    ] = None,
    old_hours: Annotated[float | None, deprecated("--hours", "--duration-h", min=0.01)] = None,
    seed: OnlineSeedOpt = 0,
    model: ModelOpt = None,
    old_model: OldModelOpt = None,
    beacon_period_s: BeaconPeriodOpt = 60.0,
    beacon_delay_s: BeaconDelayOpt = 2.0,
    memory_s: Annotated[
        float,
        typer.Option(
            "--memory-s",
            help="Forgetting time constant of the rate estimates (s; inf: none).",
            min=0.001,
        ),
    ] = 1800.0,
    warmup_s: Annotated[
        float | None,
        typer.Option(
            "--warmup-s",
            help="Messages generated before this are not counted (default 10 % of the flight).",
        ),
    ] = None,
    episodes: EpisodesOpt = None,
    online_episodes: Annotated[
        int,
        typer.Option(
            "--online-episodes",
            help="td0: online TD(0) flights on the traffic model after training.",
            min=0,
        ),
    ] = ONLINE_EPISODES,
    as_json: JsonOpt = False,
) -> None:
    """AD (95 % CI), delivery ratio and loss of a controller flown online for --duration-h."""
    model = either(model, old_model, "--from", "--model", None)
    hours = either(duration_h, old_hours, "--duration-h", "--hours", 10.0)
    sc = resolve_scenario(scenario)
    default = Knowledge()
    given = (beacon_period_s, beacon_delay_s) != (default.beacon_period_s, default.beacon_delay_s)
    if knowledge != KnowledgeChoice.beacons and given:
        raise MavferryError("--beacon-period-s / --beacon-delay-s: only with --knowledge beacons")
    know = Knowledge(
        mode=knowledge.value,
        beacon_period_s=beacon_period_s,
        beacon_delay_s=beacon_delay_s,
        memory_s=memory_s,
    )
    rep = simulate(
        sc, str(controller.value), know, hours=hours, seed=seed, model_dir=model,
        warmup_s=warmup_s, online_episodes=online_episodes, episodes=episodes,
    )  # fmt: skip
    if emitted(rep, as_json):
        return
    r = rep.result
    con = out_console(as_json)
    con.print(
        table(
            f"{sc.name}: {rep.controller} with {know.mode} knowledge, {hours:g} h, seed {seed} "
            f"({sc.traffic.model} traffic)",
            ["AD s (±95%)", "delivered", "lost", "messages", "decisions", "decide ms (mean/max)",
             "train s"],
            [[f"{r.ad_s:.2f} ± {r.ad_ci95_s:.2f}", f"{100 * r.delivery_ratio:.2f}%", r.lost,
              r.generated, r.decisions, f"{r.decide_ms_mean:.3f} / {r.decide_ms_max:.1f}",
              "-" if rep.train_s is None else f"{rep.train_s:.1f}"]],
        )
    )  # fmt: skip
    con.print(
        f"oracle fixed cycle {','.join(rep.oracle_route)}; AD counts messages generated after {r.warmup_s:g} s"
    )
