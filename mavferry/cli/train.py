"""``mavferry train``: learn a route with td0 or dqn, compare it with the baselines, save it.

torch is imported only for ``--algo dqn`` (or ``--load`` of a dqn model).
``--kinematics multicopter`` trains the learners on the multicopter step
durations (:class:`mavferry.dtn.env.FerryEnv`) and scores every route under
that model; the saved model records it and ``--load`` re-extracts under it.
"""

from __future__ import annotations

import json
import resource
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from mavferry.cli.common import app, check_new_file, emit_json, out_console, table
from mavferry.cli.mission import WpnavRadiusOpt, vehicle_profile, warn_cap
from mavferry.cli.plan import KinematicsChoice, VehicleOpt, route_row, with_vehicle
from mavferry.core.errors import MavferryError
from mavferry.core.io import bundled_scenario, json_ready
from mavferry.core.route import Route
from mavferry.core.scenario import Scenario, load_scenario
from mavferry.core.vehicle import Kinematics, VehicleProfile, check_kinematics
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.model import FerryModel, matched_beta
from mavferry.learners import registry
from mavferry.learners.common import (
    TrainResult,
    recent_mean,
)
from mavferry.learners.registry import load_agent
from mavferry.planners.extract import Extraction, extract_route
from mavferry.timing.legs import cycle_times, lower_bound_under

ALGOS = registry.names()
OUT_FILES = ("route.json", "metrics.json", "learning_curve.png")


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def resolve_scenario(arg: str) -> Scenario:
    """A scenario file, or the name of a bundled one (``network1``)."""
    path = Path(arg)
    if not path.exists() and "/" not in arg and not arg.endswith(".toml"):
        path = bundled_scenario(arg)
    return load_scenario(path)


def run_training(
    scenario: Scenario,
    algo: str,
    *,
    episodes: int | None,
    seed: int,
    progress: bool,
    kinematics: Kinematics = "constant",
    profile: VehicleProfile | None = None,
) -> TrainResult:
    """Train ``algo`` with its default config (``episodes`` overrides), with a tqdm bar,
    on the step durations of ``kinematics`` (``profile``: the multicopter's, default
    the scenario's ``[vehicle]``). Under multicopter β is :func:`matched_beta` of the
    config's (the same discount per average action as under constant velocity)."""
    bar: Any = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=0, file=sys.stderr, unit="ep", desc=f"{algo} {scenario.name}")

    returns: list[float] = []

    def tick(done: int, total: int, eps: float, ret: float) -> None:
        if bar is None:
            return
        bar.total = total
        returns.append(ret)
        bar.update(done - bar.n)
        if done % 10 == 0 or done == total:
            bar.set_postfix(eps=f"{eps:.3f}", ret=f"{recent_mean(returns):.4g}", refresh=False)

    try:
        if algo == "td0":
            from mavferry.learners import td0

            kw: dict[str, Any] = {"seed": seed}
            if episodes is not None:
                kw["episodes"] = episodes
            kw["beta"] = matched_beta(scenario, td0.TD0Config().beta, kinematics, profile)
            cfg = td0.TD0Config(**kw)
            return td0.train(cfg, _env(scenario, cfg, kinematics, profile), progress=tick)
        from mavferry.learners import dqn

        kw = {"seed": seed}
        if episodes is not None:
            kw["episodes"] = episodes
        kw["beta"] = matched_beta(scenario, dqn.DQNConfig().beta, kinematics, profile)
        dcfg = dqn.DQNConfig(**kw)
        return dqn.train(dcfg, _env(scenario, dcfg, kinematics, profile), progress=tick)
    finally:
        if bar is not None:
            bar.close()


def _env(
    scenario: Scenario, cfg: Any, kinematics: Kinematics, profile: VehicleProfile | None
) -> FerryEnv:
    return FerryEnv(
        scenario,
        beta=cfg.beta,
        max_steps=cfg.max_steps,
        kinematics=kinematics,
        profile=profile,
    )


def polish(
    scenario: Scenario,
    route: Route,
    kinematics: Kinematics = "constant",
    profile: VehicleProfile | None = None,
) -> Route:
    """Local search on the analytic AD (under ``kinematics``) from ``route`` (``--polish``)."""
    from mavferry.planners.baselines import local_search

    if kinematics != "constant":
        from mavferry.timing.search import best_cycle_under

        return best_cycle_under(
            scenario,
            kinematics,
            starts=[route],
            profile=profile,
            max_len=max(2 * scenario.n + 2, len(route)),
            exhaustive_limit=0,
            restarts=0,
        )

    max_len = max(2 * scenario.n + 2, len(route))
    _, idx = local_search(scenario, route.validate(scenario), max_len=max_len)
    return Route.from_indices(scenario, idx).canonical()


def learned_row(
    scenario: Scenario,
    label: str,
    route: Route,
    *,
    seed: int,
    laps: int,
    kinematics: Kinematics = "constant",
    profile: VehicleProfile | None = None,
) -> dict[str, Any]:
    """:func:`route_row`, or for a route missing nodes an infinite AD and no simulation."""
    if set(route.nodes) == set(scenario.ids):
        return route_row(
            scenario, label, route, seed=seed, laps=laps, kinematics=kinematics, profile=profile
        )
    return {
        "name": label,
        "route": list(route.nodes),
        "ad_s": float("inf"),
        "sim_ad_s": float("nan"),
        "sim_ci95_s": float("nan"),
        "delivery_ratio": float("nan"),
        "vs_lower_bound": float("inf"),
        "lap_m": route.length_m(scenario),
        "lap_s": cycle_times(scenario, kinematics, profile).lap_s(route.indices(scenario)),
        "kinematics": kinematics,
        "missing": [k for k in scenario.ids if k not in route.nodes],
    }


def save_outputs(
    out: Path, res: TrainResult, payload: dict[str, Any], *, scenario_arg: str
) -> list[Path]:
    """Model, route.json, metrics.json and learning_curve.png into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    written = [res.agent.save(out)]
    route_doc = {
        "route": list(res.route.nodes),
        "scenario": res.scenario.name,
        "scenario_file": str(Path(scenario_arg).resolve())
        if Path(scenario_arg).exists()
        else scenario_arg,
        "algo": res.algo,
        "seed": payload["seed"],
        "ad_s": payload["ad_s"],
        "extraction": res.extraction.how,
        "kinematics": res.agent.model.kinematics,
    }
    (out / "route.json").write_text(json.dumps(route_doc, indent=2) + "\n")
    metrics = {**payload, "config": res.config, "curve": res.curve.as_dict()}
    (out / "metrics.json").write_text(json.dumps(json_ready(metrics), indent=2) + "\n")
    plot_curve(res, out / "learning_curve.png")
    written += [out / name for name in OUT_FILES]
    return written


def plot_curve(res: TrainResult, path: Path) -> None:
    """Per-episode return and delivered-message AD (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    ax1.plot(res.curve.returns, lw=0.8)
    ax1.set_ylabel("episode return (eq. 6)")
    ax2.plot(res.curve.ad_s, lw=0.8, color="tab:orange")
    ax2.set_ylabel("AD of delivered msgs (s)")
    ax2.set_xlabel("episode")
    fig.suptitle(
        f"{res.algo} on {res.scenario.name}: route {res.route} ({res.extraction.ad_s:.1f} s)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


TrainKinematicsOpt = Annotated[
    KinematicsChoice | None,
    typer.Option(
        "--kinematics",
        help="Timing model the learners train on and the routes are scored under: constant "
        "velocity, or the multicopter of the scenario's [vehicle] (default constant; with "
        "--load, the model's own).",
        show_default=False,
    ),
]


@app.command("train")
def train_cmd(
    scenario: Annotated[
        str | None,
        typer.Argument(
            help="Scenario TOML file or bundled name (network1); optional with --load.",
            show_default=False,
        ),
    ] = None,
    algo: Annotated[str, typer.Option("--algo", help="Learner: td0 or dqn.")] = "td0",
    episodes: Annotated[
        int | None, typer.Option("--episodes", help="Training episodes (default: the algo's).")
    ] = None,
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of training and evaluation.", min=0)
    ] = 0,
    out: Annotated[
        Path | None, typer.Option("--out", help="Write model, route.json, metrics.json, PNG here.")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite files in --out.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object on stdout.")] = False,
    load: Annotated[
        Path | None, typer.Option("--load", help="Re-extract the route of a model saved by --out.")
    ] = None,
    polish_opt: Annotated[
        bool,
        typer.Option("--polish", help="Also report a local search from the learned route."),
    ] = False,
    laps: Annotated[int, typer.Option(help="Laps of the event simulation.", min=10)] = 400,
    kinematics: TrainKinematicsOpt = None,
    vehicle: VehicleOpt = None,
    wpnav_radius_m: WpnavRadiusOpt = None,
) -> None:
    """Train a learner, extract its route and compare it with the baselines."""
    if algo not in ALGOS:
        raise MavferryError(f"--algo {algo!r}: choose one of {', '.join(ALGOS)}")
    if episodes is not None and episodes < 1:
        raise MavferryError(f"--episodes {episodes}: must be >= 1")
    kin_opt = None if kinematics is None else check_kinematics(kinematics.value)
    if load is not None:
        scenario, res_ex, algo, train_s = _load(load, scenario)
        sc = with_vehicle(resolve_scenario(scenario), vehicle)
        res: TrainResult | None = None
        extraction, model = res_ex(sc)
        kin: Kinematics = kin_opt or model.kinematics
        # the table: the model's own profile unless the command line gives one
        own = vehicle is None and wpnav_radius_m is None and kin == model.kinematics
        profile = model.profile if own else vehicle_profile(sc, wpnav_radius_m)
        rss = peak_rss_mb()
    else:
        if scenario is None:
            raise MavferryError("missing SCENARIO (a TOML file or a bundled name)")
        sc = with_vehicle(resolve_scenario(scenario), vehicle)
        kin = kin_opt or "constant"
        profile = vehicle_profile(sc, wpnav_radius_m)
        if out is not None:
            for name in (*registry.get(algo).model_files, *OUT_FILES):
                check_new_file(out / name, force)
        if kin == "multicopter":
            warn_cap(sc, profile, kin)
        prof_arg = None if kin == "constant" else profile
        res = run_training(
            sc, algo, episodes=episodes, seed=seed, progress=True, kinematics=kin, profile=prof_arg
        )
        rss = peak_rss_mb()
        extraction, train_s = res.extraction, res.train_s
    from mavferry.planners.baselines import best_cycle, round_robin, tsp

    route = extraction.route
    row_kw: dict[str, Any] = {"seed": seed, "laps": laps, "kinematics": kin, "profile": profile}
    rows = [learned_row(sc, algo, route, **row_kw)]
    polished = None
    if polish_opt:
        polished = polish(sc, route, kin, profile)
        rows.append(route_row(sc, f"{algo}+local-search", polished, **row_kw))
    plans = {"round-robin": round_robin(sc), "tsp": tsp(sc), "best-cycle": best_cycle(sc)}
    if kin == "multicopter":
        from mavferry.timing.search import best_cycle_under

        starts = [*plans.values()] + ([route] if "missing" not in rows[0] else [])
        plans["best-cycle-mc"] = best_cycle_under(sc, kin, starts=starts, profile=profile)
    for name, plan in plans.items():
        rows.append(route_row(sc, name, plan, **row_kw))
    lb = lower_bound_under(sc, kin, profile)
    payload: dict[str, Any] = {
        "scenario": sc.name,
        "algo": algo,
        "seed": seed,
        "kinematics": kin,
        "route": list(route.nodes),
        "ad_s": rows[0]["ad_s"],
        "sim_ad_s": rows[0]["sim_ad_s"],
        "sim_ci95_s": rows[0]["sim_ci95_s"],
        "extraction": extraction.how,
        "train_s": train_s,
        "peak_rss_mb": rss,
        "lower_bound_s": lb,
        "episodes": None if res is None else res.config["episodes"],
        "steps": None if res is None else res.steps,
        "polished": None if polished is None else rows[1],
        "routes": rows,
    }
    if res is not None and out is not None:
        save_outputs(out, res, payload, scenario_arg=scenario)
    if as_json:
        emit_json(payload)
        return
    con = out_console(as_json)
    model_txt = "" if kin == "constant" else f", {kin} kinematics"
    con.print(
        table(
            f"{sc.name}: {algo} (seed {seed}) vs baselines, lower bound {lb:.2f} s{model_txt}",
            ["planner", "route", "AD s", "sim AD s (±95%)", "AD/LB", "lap s"],
            [
                [
                    r["name"],
                    ",".join(r["route"]),
                    r["ad_s"],
                    f"{r['sim_ad_s']:.2f} ± {r['sim_ci95_s']:.2f}",
                    r["vs_lower_bound"],
                    r["lap_s"],
                ]
                for r in rows
            ],
        )
    )
    how = "repeating cycle" if extraction.settled else "never settled: best window of the rollout"
    if "missing" in rows[0]:
        how = f"a rollout of the policy; it never visits {', '.join(rows[0]['missing'])} (AD infinite)"
    train_txt = "-" if train_s is None else f"{train_s:.1f} s"
    con.print(f"route from {how}; train wall time {train_txt}; peak RSS {rss:.0f} MB")
    if out is not None and res is not None:
        con.print(f"wrote {out}/ ({registry.get(algo).model_files[0]}, {', '.join(OUT_FILES)})")


def _load(model_dir: Path, scenario: str | None) -> tuple[str, Any, str, float | None]:
    """Read route.json / metrics.json of a saved run; a closure re-extracting its route
    (under the model the agent recorded) and returning it with that model."""
    doc_path = model_dir / "route.json"
    if not doc_path.is_file():
        raise MavferryError(
            f"{doc_path}: not found (is {model_dir} a `mavferry train --out` folder?)"
        )
    try:
        doc = json.loads(doc_path.read_text())
    except json.JSONDecodeError as exc:
        raise MavferryError(f"{doc_path}: not valid JSON ({exc})") from None
    scenario = scenario or doc.get("scenario_file") or doc.get("scenario")
    if not scenario:
        raise MavferryError(f"{doc_path}: names no scenario; pass SCENARIO")
    train_s = None
    metrics = model_dir / "metrics.json"
    if metrics.is_file():
        train_s = json.loads(metrics.read_text()).get("train_s")

    def extract(sc: Scenario) -> tuple[Extraction, FerryModel]:
        try:
            agent = load_agent(model_dir, sc)
        except (FileNotFoundError, ValueError) as exc:
            raise MavferryError(str(exc)) from None
        return extract_route(sc, agent.model, agent.policy), agent.model

    return scenario, extract, str(doc.get("algo", "td0")), train_s
