"""What a worker runs: train one algorithm on one scenario with one seed, score the route.

This is the only algorithm-specific module of the sweep. :data:`ALGORITHMS` maps an
algorithm name to *import references* (``"module:attribute"``) of its frozen config
dataclass and its ``train(cfg, scenario) -> TrainResult`` function; the references
travel inside each task and are imported in the worker, so a worker needs nothing
from the driver but the task itself.
"""

from __future__ import annotations

import math
import os
import socket
import sys
import time
import traceback
from dataclasses import asdict, is_dataclass
from typing import TYPE_CHECKING, Any

from mavferry.sweep.algos import resolve

if TYPE_CHECKING:
    from mavferry.sweep.grid import TaskSpec


# ---- peak memory of one task in a reused worker -------------------------------------
def reset_peak_rss() -> bool:
    """Reset this process's peak RSS (Linux ``clear_refs`` 5); False where unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def peak_rss_mb() -> float:
    """Peak resident set size of this process in MiB (since the last reset, on Linux)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _limit_threads() -> None:
    """One intra-op thread per task: the engines run one task per CPU."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() != 1:
        torch.set_num_threads(1)


def run_training_task(spec: TaskSpec) -> dict[str, Any]:
    """Train ``spec.algo`` on ``spec.scenario`` with ``spec.params`` and ``spec.seed``.

    Returns the task's measurements (JSON-safe): the extracted route, its analytic AD
    (the referee), the training wall time, the task's peak RSS, where it ran.
    """
    from mavferry.core.route import RouteError
    from mavferry.dtn.metrics import analytic_ad

    reset_peak_rss()
    t0 = time.perf_counter()
    config_cls = resolve(spec.config_ref)
    train = resolve(spec.train_ref)
    _limit_threads()
    cfg = config_cls(**dict(spec.params), seed=spec.seed)
    result = train(cfg, spec.scenario)
    route = result.route.canonical()
    extraction = getattr(result, "extraction", None)
    config = result.config if isinstance(getattr(result, "config", None), dict) else None
    if config is None and is_dataclass(cfg) and not isinstance(cfg, type):
        config = asdict(cfg)
    try:
        ad_s, complete = analytic_ad(spec.scenario, route), True
    except RouteError:
        # An undertrained policy may fly a cycle that skips nodes: their messages wait forever.
        ad_s, complete = math.inf, False
    return {
        "route": list(route.nodes),
        "ad_s": ad_s,
        "complete": complete,
        "settled": getattr(extraction, "settled", None),
        "train_s": float(result.train_s),
        "steps": getattr(result, "steps", None),
        "task_s": time.perf_counter() - t0,
        "peak_rss_mb": peak_rss_mb(),
        "config": config,
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "code": _code_root(),
    }


def _code_root() -> str:
    """The folder this worker imported mavferry from (checks that workers run our tree)."""
    import mavferry

    return os.path.dirname(os.path.dirname(os.path.abspath(mavferry.__file__)))


def guarded(spec: TaskSpec) -> dict[str, Any]:
    """Run the task; an exception becomes ``{"ok": False, "error": ..., "traceback": ...}``.

    This is the function the engines ship to workers, so that a failing task is
    reported the same way whatever runs it. Only a dying worker reaches the engine.
    """
    try:
        return {"ok": True, **run_training_task(spec)}
    except Exception as exc:
        return {
            "ok": False,
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(),
            "host": socket.gethostname(),
            "pid": os.getpid(),
        }
