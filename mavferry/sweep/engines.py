"""Engines: where the tasks run. One small interface, written against by the runner.

An :class:`Engine` starts tasks (``_submit``), waits for some to finish (``_wait``)
and collects them (``_collect``); the scheduling loop :meth:`Engine.run` is shared:
it keeps at most :meth:`Engine.slots` tasks in flight and yields :class:`Event`s.

- :class:`LocalEngine`: a ``concurrent.futures.ProcessPoolExecutor`` (spawn context).
- :class:`RayEngine`: Ray tasks, on a local Ray instance or an existing cluster.

A task's own exception is caught in the worker (:func:`mavferry.sweep.tasks.guarded`).
What reaches an engine is a worker that *died* (killed, segfault, ``os._exit``). Ray
names the task whose worker died; a process pool only says it is broken, so every
task then in flight is a suspect: suspects are re-run one at a time, and a task that
is in flight when a worker dies twice is reported failed (innocent ones finish).
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import shutil
import tempfile
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavferry.core.errors import MavferryError
from mavferry.sweep.grid import TaskSpec
from mavferry.sweep.tasks import guarded

TaskFn = Callable[[TaskSpec], dict[str, Any]]

#: How many times a task may be in flight when a process-pool worker dies.
MAX_STRIKES = 2


@dataclass(frozen=True)
class Outcome:
    """What came back for one task: the worker's dict, or why there is none."""

    spec: TaskSpec
    result: dict[str, Any] = field(default_factory=dict)
    lost: bool = False
    """True: the worker died with this task (and maybe others) in flight."""
    error: str | None = None
    """Why the engine has no result (a dead worker), else None."""


@dataclass(frozen=True)
class Event:
    """``kind``: "start" (spec), "done" (outcome) or "tick" (nothing finished lately)."""

    kind: str
    spec: TaskSpec | None = None
    outcome: Outcome | None = None
    running: int = 0


class Engine(ABC):
    """Runs tasks; subclasses say how to submit, wait and collect."""

    name: str = "engine"

    def __init__(self, workers: int | None = None, *, fresh: bool = True) -> None:
        if workers is not None and workers < 1:
            raise MavferryError(f"--workers {workers}: need at least 1")
        self.workers = workers
        self.fresh = fresh
        """A new worker process for every task (else workers are reused)."""

    # ---- lifecycle -----------------------------------------------------------------
    @abstractmethod
    def open(self) -> None:
        """Start (or connect to) the workers."""

    @abstractmethod
    def close(self, *, cancel: bool = False) -> None:
        """Stop them (``cancel``: without waiting for tasks in flight)."""

    def __enter__(self) -> Engine:
        self.open()
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        self.close(cancel=exc_type is not None)

    def describe(self) -> str:
        """One line for the progress header."""
        return f"{self.name} engine, {self.slots()} workers"

    # ---- what subclasses provide ---------------------------------------------------
    @abstractmethod
    def slots(self) -> int:
        """How many tasks to keep in flight."""

    @abstractmethod
    def _submit(self, fn: TaskFn, spec: TaskSpec) -> Hashable:
        """Start ``fn(spec)``; return a handle."""

    @abstractmethod
    def _wait(self, handles: Sequence[Hashable], timeout: float) -> list[Hashable]:
        """The handles that have finished (waiting at most ``timeout`` s for the first)."""

    @abstractmethod
    def _collect(self, handle: Hashable, spec: TaskSpec) -> Outcome:
        """The outcome of a finished handle."""

    def _recover(self) -> None:  # noqa: B027  (optional hook)
        """Called after a lost outcome, before anything is resubmitted."""

    # ---- the shared scheduling loop ------------------------------------------------
    def run(
        self, specs: Sequence[TaskSpec], fn: TaskFn = guarded, *, tick_s: float = 0.5
    ) -> Iterator[Event]:
        """Run every spec; yield start/done/tick events as they happen."""
        pending: deque[TaskSpec] = deque(specs)
        suspects: deque[TaskSpec] = deque()
        strikes: dict[str, int] = {}
        inflight: dict[Hashable, TaskSpec] = {}
        while pending or suspects or inflight:
            # A suspect runs alone, so that a second death names the culprit.
            if suspects:
                if not inflight:
                    spec = suspects.popleft()
                    inflight[self._submit(fn, spec)] = spec
                    yield Event("start", spec=spec, running=len(inflight))
            else:
                while pending and len(inflight) < self.slots():
                    spec = pending.popleft()
                    inflight[self._submit(fn, spec)] = spec
                    yield Event("start", spec=spec, running=len(inflight))
            done = self._wait(list(inflight), tick_s)
            if not done:
                yield Event("tick", running=len(inflight))
                continue
            outcomes = [self._collect(h, inflight.pop(h)) for h in done]
            if any(o.lost for o in outcomes):
                # A dead pool worker takes every task in flight down with it.
                outcomes += [self._collect(h, s) for h, s in inflight.items()]
                inflight.clear()
                self._recover()
            for out in outcomes:
                if out.lost:
                    n = strikes[out.spec.task_id] = strikes.get(out.spec.task_id, 0) + 1
                    if n < MAX_STRIKES:
                        suspects.append(out.spec)
                        continue
                    out = Outcome(out.spec, lost=True, error=f"{out.error}, {n} times")
                yield Event("done", outcome=out, running=len(inflight))


def _spawn_env() -> dict[str, str]:
    """Environment additions for workers: one BLAS/OpenMP thread each."""
    return {k: "1" for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}


class LocalEngine(Engine):
    """A process pool on this machine: a clean interpreter (spawn) for every task, so that
    a task's peak memory is its own and no state (imports, RNGs, torch threads) leaks
    from one task into the next; the price is about a second of start-up per task."""

    name = "local"

    def __init__(self, workers: int | None = None, *, fresh: bool = True) -> None:
        super().__init__(workers, fresh=fresh)
        self._n = workers or os.cpu_count() or 1
        self._pool: cf.ProcessPoolExecutor | None = None

    def slots(self) -> int:
        return self._n

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        saved = {k: os.environ.get(k) for k in _spawn_env()}
        for k, v in _spawn_env().items():
            os.environ.setdefault(k, v)
        try:
            pool = cf.ProcessPoolExecutor(
                max_workers=self._n,
                mp_context=multiprocessing.get_context("spawn"),
                max_tasks_per_child=1 if self.fresh else None,
            )
        finally:
            for k, old in saved.items():
                if old is None:
                    os.environ.pop(k, None)
        return pool

    def open(self) -> None:
        self._pool = self._new_pool()

    def close(self, *, cancel: bool = False) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if cancel:
            procs = list(getattr(pool, "_processes", {}).values())  # no public handle
            pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                p.terminate()
            for p in procs:
                p.join(timeout=5)
        else:
            pool.shutdown(wait=True)

    def _submit(self, fn: TaskFn, spec: TaskSpec) -> Hashable:
        assert self._pool is not None, "engine not open"
        try:
            return self._pool.submit(fn, spec)
        except cf.BrokenExecutor:
            self._recover()
            assert self._pool is not None
            return self._pool.submit(fn, spec)

    def _wait(self, handles: Sequence[Hashable], timeout: float) -> list[Hashable]:
        futs = [h for h in handles if isinstance(h, cf.Future)]
        done, _ = cf.wait(futs, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return list(done)

    def _collect(self, handle: Hashable, spec: TaskSpec) -> Outcome:
        assert isinstance(handle, cf.Future)
        if not handle.done():
            # Only after a pool break: it will fail too; wait for that briefly.
            cf.wait([handle], timeout=10)
        try:
            return Outcome(spec, result=handle.result(timeout=0))
        except cf.BrokenExecutor as exc:
            return Outcome(spec, lost=True, error=f"worker process died ({type(exc).__name__})")
        except cf.TimeoutError:
            handle.cancel()
            return Outcome(spec, lost=True, error="worker process died (no answer)")
        except Exception as exc:  # unpicklable result and the like
            return Outcome(spec, error=f"{type(exc).__name__}: {exc}")

    def _recover(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = self._new_pool()


RAY_MISSING = (
    "--engine ray needs Ray, which is not installed: pip install 'mavferry[ray]' "
    "(or pip install 'ray>=2.9')"
)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MavferryError(RAY_MISSING) from None
    return ray


def worker_pythonpath() -> str:
    """PYTHONPATH for Ray workers: the tree this mavferry comes from, then the driver's."""
    import mavferry

    root = str(Path(mavferry.__file__).resolve().parent.parent)
    parts = [root, *[p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]]
    return os.pathsep.join(dict.fromkeys(parts))


class RayEngine(Engine):
    """Ray tasks (one CPU each). ``address``: None starts a local Ray instance for the
    sweep; ``"auto"`` or ``"ray://HOST:PORT"`` joins an existing cluster. If Ray is already
    initialised in this process (a test, a notebook), that instance is used and left up.
    """

    name = "ray"
    # Like the process pool, a fresh worker per task unless fresh=False (max_calls=1).

    def __init__(
        self, workers: int | None = None, address: str | None = None, *, fresh: bool = True
    ) -> None:
        super().__init__(workers, fresh=fresh)
        self.address = address
        self._ray: Any = None
        self._owned = False
        self._remote: Any = None
        self._cpus = 1
        self._options: dict[str, Any] = {}
        self._temp_dir: str | None = None

    def runtime_env(self, *, job: bool) -> dict[str, Any]:
        """What the workers need: our code on their path, one thread per task.

        ``job``: for ``ray.init`` (the whole sweep); then, on a cluster (an ``address``),
        the mavferry package is also uploaded (``py_modules``), for machines without this
        checkout. Ray only uploads local folders at the job level, so a Ray instance
        started by someone else gets the environment variables per task instead.
        """
        import mavferry

        env: dict[str, Any] = {"env_vars": {"PYTHONPATH": worker_pythonpath(), **_spawn_env()}}
        if job and self.address is not None:
            env["py_modules"] = [str(Path(mavferry.__file__).resolve().parent)]
        return env

    def open(self) -> None:
        ray = self._ray = _import_ray()
        options: dict[str, Any] = {"num_cpus": 1, "max_retries": 0}
        if ray.is_initialized():
            options["runtime_env"] = self.runtime_env(job=False)
        else:
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "runtime_env": self.runtime_env(job=True),
            }
            if self.address is None:
                # A new instance for this sweep, even if a cluster runs on this machine.
                kwargs["address"] = "local"
                kwargs["num_cpus"] = self.workers or os.cpu_count() or 1
                # Its sessions, logs and sockets in a folder of its own, removed on close
                # (Ray's default, $TMPDIR/ray, outlives the sweep). A short path: Ray's
                # sockets live there and a Unix socket's path has at most 107 bytes.
                self._temp_dir = kwargs["_temp_dir"] = tempfile.mkdtemp(prefix="mavferry-ray-")
            else:
                kwargs["address"] = self.address
            try:
                ray.init(**kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                self._remove_temp_dir()
                where = self.address or "a local instance"
                raise MavferryError(
                    f"--engine ray: cannot start or reach Ray at {where}: {exc}", exit_code=1
                ) from None
            self._owned = True
        self._cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._options = options
        self._remote = ray.remote(max_calls=self._max_calls)(guarded).options(**options)

    @property
    def _max_calls(self) -> int:
        return 1 if self.fresh else 0  # Ray: 0 = a worker runs any number of tasks

    def close(self, *, cancel: bool = False) -> None:
        if self._ray is None:
            return
        if self._owned:
            self._ray.shutdown()
        self._ray = None
        self._owned = False
        self._remove_temp_dir()

    def _remove_temp_dir(self) -> None:
        """The local instance's folder, gone with it."""
        if self._temp_dir is not None:
            shutil.rmtree(self._temp_dir, ignore_errors=True)
            self._temp_dir = None

    def slots(self) -> int:
        return self.workers or self._cpus

    def _submit(self, fn: TaskFn, spec: TaskSpec) -> Hashable:
        remote = self._remote
        if fn is not guarded:
            remote = self._ray.remote(max_calls=self._max_calls)(fn).options(**self._options)
        return remote.remote(spec)

    def _wait(self, handles: Sequence[Hashable], timeout: float) -> list[Hashable]:
        refs = list(handles)
        ready, _ = self._ray.wait(refs, num_returns=1, timeout=timeout)
        if not ready:
            return []
        ready, _ = self._ray.wait(refs, num_returns=len(refs), timeout=0)
        return list(ready)

    def _collect(self, handle: Hashable, spec: TaskSpec) -> Outcome:
        ray = self._ray
        try:
            return Outcome(spec, result=ray.get(handle))
        except ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None) or exc
            return Outcome(spec, error=f"{type(cause).__name__}: {cause}")
        except ray.exceptions.RayError as exc:
            # WorkerCrashedError, NodeDiedError, OutOfMemoryError...: this task's worker died.
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            return Outcome(spec, error=f"worker died ({type(exc).__name__}: {first})")


def make_engine(
    name: str, *, workers: int | None, address: str | None, fresh: bool = True
) -> Engine:
    """``"local"`` or ``"ray"`` (MavferryError for anything else, or for a misplaced address)."""
    if name == "local":
        if address is not None:
            raise MavferryError("--address is for --engine ray")
        return LocalEngine(workers, fresh=fresh)
    if name == "ray":
        _import_ray()
        return RayEngine(workers, address, fresh=fresh)
    raise MavferryError(f"--engine {name!r}: choose local or ray")
