"""Off-the-shelf RL on ``mavferry/Ferry-v0``: Stable-Baselines3 at default settings (issue 12, item 4).

What an RL user tries first is ``gym.make("mavferry/Ferry-v0", scenario=...)`` and
sb3-contrib's ``MaskablePPO`` or SB3's ``DQN`` with default hyperparameters. This
module trains them exactly so — ``MaskablePPO("MlpPolicy", env, seed=seed)`` and
``DQN("MlpPolicy", env, seed=seed)``, nothing tuned — on the env options of
:data:`ENV_OPTIONS`, rolls the deterministic policy out on the expected-count
model (:func:`mavferry.planners.extract.extract_route`, the extractor of td0 and
dqn) and scores the cycle with the exact analytic AD, against
:func:`mavferry.planners.baselines.best_cycle` and the TSP tour.

stable-baselines3 and sb3-contrib are an optional dependency (``pip install -e
'.[rl]'``), imported only when a run starts; :func:`require_sb3` names the extra
when they are missing. ``python -m mavferry.learners.sb3bench ALGO SCENARIO SEED
STEPS [ENV_OPTIONS_JSON]`` is one run in a fresh process (one torch thread, its own peak
RSS), as ``mavferry bench sb3`` runs it; the JSON adds ``gym.make`` options to
:data:`ENV_OPTIONS`, e.g. ``{"reference": "search"}`` (issue 28: the spaces relative to
a reference cycle, :mod:`mavferry.dtn.reference`).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import os
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import mavferry  # noqa: F401  (registers mavferry/Ferry-v0)
from mavferry.core.errors import MavferryError
from mavferry.core.io import dumps_json
from mavferry.core.scenario import Scenario
from mavferry.dtn.env import FerryEnv
from mavferry.dtn.metrics import analytic_ad
from mavferry.learners.benchrun import scenario_of
from mavferry.planners.baselines import best_cycle, tsp
from mavferry.planners.extract import Extraction, Policy, extract_route

#: The algorithms of ``mavferry bench sb3``.
SB3_ALGOS = ("maskable-ppo", "dqn")

#: The one-line fix printed when the optional dependency is missing.
INSTALL_HINT = "pip install -e '.[rl]'"

#: The ``gym.make`` options each algorithm is trained with, chosen by measurement
#: (docs/learners.md, "Off-the-shelf RL: SB3"): eq. 6 scaled by 1 / (F · mean_leg²) for both;
#: for MaskablePPO also made a cost rate per step (× mean_leg / t_a: SB3 discounts per step,
#: not per second, and on eq. 6 an early policy is drawn to the shortest leg); DQN has no
#: action masks, so the wait is removed from its action set (as a rate, DQN did worse:
#: 2 of 3 seeds missed nodes at 4,096 steps on network1, against 0 of 5 on eq. 6 scaled).
ENV_OPTIONS: dict[str, dict[str, Any]] = {
    "maskable-ppo": {"reward_scale": "auto", "reward_rate": True},
    "dqn": {"reward_scale": "auto", "wait_action": False},
}


def require_sb3(algo: str) -> Any:
    """The SB3 class of ``algo`` (imported lazily); a :class:`MavferryError` (exit 2) naming
    ``pip install -e '.[rl]'`` when stable-baselines3 / sb3-contrib are not installed."""
    if algo not in SB3_ALGOS:
        raise MavferryError(f"algo {algo!r} is not one of {', '.join(SB3_ALGOS)}")
    module, name = ("sb3_contrib", "MaskablePPO") if algo == "maskable-ppo" else (
        "stable_baselines3", "DQN")  # fmt: skip
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError:
        pkg = "sb3-contrib" if module == "sb3_contrib" else "stable-baselines3"
        raise MavferryError(f"{algo} needs {pkg}, which is not installed: {INSTALL_HINT}") from None


def check_sb3(algo: str) -> None:
    """Like :func:`require_sb3` without importing anything (no torch in the caller)."""
    if algo not in SB3_ALGOS:
        raise MavferryError(f"algo {algo!r} is not one of {', '.join(SB3_ALGOS)}")
    for module, pkg in (("stable_baselines3", "stable-baselines3"), ("sb3_contrib", "sb3-contrib")):
        if module == "sb3_contrib" and algo != "maskable-ppo":
            continue
        if importlib.util.find_spec(module) is None:
            raise MavferryError(f"{algo} needs {pkg}, which is not installed: {INSTALL_HINT}")


def train(
    scenario: Scenario,
    algo: str,
    *,
    steps: int,
    seed: int = 0,
    hyperparams: dict[str, Any] | None = None,
    env_options: dict[str, Any] | None = None,
) -> tuple[Any, FerryEnv, float, float]:
    """Train ``algo`` for ``steps`` env steps (CPU) with SB3's default hyperparameters, or
    those of ``hyperparams`` (SB3 keywords, e.g. ``{"n_steps": 512}``) on the env options
    of :data:`ENV_OPTIONS` updated by ``env_options``.

    Returns the SB3 model, the env it was trained on (unwrapped), the wall time (s) of the
    model's construction and ``learn``, and that of ``gym.make`` (s)."""
    cls = require_sb3(algo)
    t_env = time.perf_counter()
    opts = {**ENV_OPTIONS[algo], **(env_options or {})}  # env_options win
    env = gym.make("mavferry/Ferry-v0", scenario=scenario, **opts)
    env_s = time.perf_counter() - t_env
    t0 = time.perf_counter()
    model = cls("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **(hyperparams or {}))
    # SB3's default logger makes an empty folder tempdir/SB3-<date> on every ``learn``
    # (``configure`` creates its folder even with no output format): a logger with no
    # outputs and no folder writes nothing outside the caller's output folder.
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_timesteps=steps)
    wall_s = time.perf_counter() - t0
    ferry = env.unwrapped
    assert isinstance(ferry, FerryEnv)
    return model, ferry, wall_s, env_s


def policy_of(model: Any, ferry: FerryEnv, *, masked: bool) -> Policy:
    """The deterministic SB3 policy as an extractor policy (waiting, aboard, pos[, prev]) → node.

    The observation is the env's own (:meth:`FerryEnv.observe`, on expected counts);
    ``masked``: the action mask of the state (:meth:`FerryEnv.slot_nodes`) is passed to
    ``predict`` (MaskablePPO). Relative to a reference cycle the phase of ρ is part of the
    state: the policy keeps it along a rollout as the env does (a rollout starts from empty
    buffers, where the phase is the start node's first visit in ρ)."""
    frame = ferry.frame
    track: dict[str, int] = {}

    def policy(waiting: np.ndarray, aboard: np.ndarray, pos: int, prev: int | None = None) -> int:
        phase = None
        if frame is not None:
            fresh = not waiting.any() and not aboard.any()
            if fresh or track.get("pos") != pos:
                track["phase"] = frame.start_phase(pos)
            phase = track["phase"]
        obs = ferry.observe(waiting, aboard, pos, prev, phase)
        if masked:
            mask = ferry.slot_nodes(pos, phase) >= 0
            action, _ = model.predict(obs, deterministic=True, action_masks=mask)
        else:
            action, _ = model.predict(obs, deterministic=True)
        node = ferry.node_of(int(action), pos, phase)
        if frame is not None and phase is not None:
            track["phase"], track["pos"] = frame.next_phase(phase, node), node
        return node

    return policy


@dataclass(frozen=True)
class SB3Run:
    """One row of ``mavferry bench sb3``."""

    scenario: str
    nodes: int
    algo: str
    steps: int
    seed: int
    env_options: str
    """The ``gym.make`` options, as written (``reward_scale='auto', wait_action=False``)."""
    hyperparams: str
    """SB3 keywords that differ from SB3's defaults (empty: the defaults)."""
    train_s: float
    """Wall time of the model's construction and ``learn`` (s)."""
    route: str
    how: str
    """``cycle``, ``best-window`` or ``misses-nodes`` (:attr:`Extraction.how`)."""
    covers: bool
    """The route visits every node."""
    ad_s: float
    """Analytic AD of the extracted route (inf when it misses a node)."""
    best_ad_s: float
    """Analytic AD of :func:`best_cycle`."""
    tsp_ad_s: float
    """Analytic AD of the TSP tour."""
    peak_rss_mb: float
    env_s: float = 0.0
    """Wall time of ``gym.make`` (s): with ``reference="search"`` the env's own search."""
    reference: str = ""
    """The env's reference cycle ρ (node ids), empty on the node-indexed spaces."""
    reference_ad_s: float | None = None
    """Analytic AD of ρ (None on the node-indexed spaces)."""

    @property
    def vs_best(self) -> float:
        """AD ÷ the best-cycle AD."""
        return self.ad_s / self.best_ad_s

    @property
    def vs_tsp(self) -> float:
        """AD ÷ the TSP tour's AD."""
        return self.ad_s / self.tsp_ad_s

    @property
    def vs_reference(self) -> float | None:
        """AD ÷ the env's reference cycle's AD (None on the node-indexed spaces)."""
        return None if self.reference_ad_s is None else self.ad_s / self.reference_ad_s

    def as_json(self) -> dict[str, Any]:
        """JSON-ready (an infinite AD is ``null``)."""
        out = asdict(self)
        out["vs_best"] = self.vs_best
        out["vs_tsp"] = self.vs_tsp
        out["vs_reference"] = self.vs_reference
        for k in ("ad_s", "vs_best", "vs_tsp", "vs_reference"):
            if out[k] is not None and not math.isfinite(out[k]):
                out[k] = None
        return out


def options_text(opts: dict[str, Any]) -> str:
    """``reward_scale='auto', wait_action=False``."""
    return ", ".join(f"{k}={v!r}" for k, v in opts.items())


def extract(model: Any, ferry: FerryEnv, algo: str) -> Extraction:
    """The route the trained deterministic policy flies (every start node, best kept)."""
    pol = policy_of(model, ferry, masked=algo == "maskable-ppo")
    return extract_route(ferry.scenario, ferry.model, pol)


def run(
    scenario: Scenario,
    algo: str,
    *,
    steps: int,
    seed: int = 0,
    hyperparams: dict[str, Any] | None = None,
    env_options: dict[str, Any] | None = None,
) -> SB3Run:
    """Train, extract, score: one :class:`SB3Run` (arguments as :func:`train`)."""
    model, ferry, wall_s, env_s = train(
        scenario, algo, steps=steps, seed=seed, hyperparams=hyperparams, env_options=env_options
    )
    ex = extract(model, ferry, algo)
    frame = ferry.frame
    return SB3Run(
        scenario=scenario.name,
        nodes=scenario.n,
        algo=algo,
        steps=steps,
        seed=seed,
        env_options=options_text({**ENV_OPTIONS[algo], **(env_options or {})}),
        hyperparams=options_text(hyperparams or {}),
        train_s=wall_s,
        route=",".join(ex.route.nodes),
        how=ex.how,
        covers=ex.covers,
        ad_s=ex.ad_s,
        best_ad_s=analytic_ad(scenario, best_cycle(scenario)),
        tsp_ad_s=analytic_ad(scenario, tsp(scenario)),
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        env_s=env_s,
        reference="" if frame is None else ",".join(scenario.ids[i] for i in frame.ref),
        reference_ad_s=None if frame is None else frame.ad_s,
    )


def run_isolated(
    algo: str,
    spec: str,
    *,
    steps: int,
    seed: int,
    timeout_s: float,
    env_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """:func:`run` in a fresh interpreter with one torch/OpenMP thread; its JSON row, or
    ``{"error": ...}`` (timed out, failed, or the optional dependency missing)."""
    cmd = [sys.executable, "-m", "mavferry.learners.sb3bench", algo, spec, str(seed), str(steps),
           dumps_json(env_options or {})]  # fmt: skip
    return json_worker(cmd, {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}, timeout_s)


def json_worker(cmd: list[str], env: dict[str, str], timeout_s: float) -> dict[str, Any]:
    """Run ``cmd`` (with ``env`` added to ours); the JSON object of its last stdout line, or
    ``{"error": ...}`` when it timed out or failed (the last line of its stderr)."""
    try:
        proc = subprocess.run(
            cmd,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env={**os.environ, **env},
            check=False,
        )
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout_s:.0f} s"}
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return {"error": f"exit {proc.returncode}: {tail}"}
    row: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return row


def main(argv: list[str]) -> None:
    """Worker: ``ALGO SCENARIO SEED STEPS [ENV_OPTIONS_JSON]`` → one JSON line on stdout."""
    algo, spec, seed, steps = argv[0], argv[1], int(argv[2]), int(argv[3])
    opts = json.loads(argv[4]) if len(argv) > 4 else {}
    try:
        res = run(scenario_of(spec), algo, steps=steps, seed=seed, env_options=opts)
    except MavferryError as exc:
        sys.stderr.write(f"{exc}\n")
        sys.exit(exc.exit_code)
    sys.stdout.write(dumps_json(res.as_json()) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
