"""Start ``sitl-stub`` as a subprocess on a free loopback port (for validate, benches and tests).

mavferry never imports :mod:`sitl_stub`; it runs ``python -m sitl_stub`` with the
same interpreter::

    with LocalStub(speedup=0, home=(lat, lon, alt)) as stub:
        link = VehicleLink.connect(stub.url, timeout=10)

The stub listens on ``udpin:127.0.0.1:PORT`` and :attr:`LocalStub.url` is the
matching ``udpout:`` address for the ground side. It is started with
``--parent-pid`` (it exits when this process dies) and ``--exit-idle-s``
(it exits when nobody talks to it), and :meth:`LocalStub.stop` kills it, so
it can never outlive its user — on errors and Ctrl-C as well.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import NoReturn

from mavferry.core.errors import MavferryError
from mavferry.core.vehicle import VehicleProfile
from mavferry.timing.flight import FlightModel


def profile_args(profile: VehicleProfile) -> tuple[str, ...]:
    """``sitl-stub`` flags that give the stub ``profile`` (radius and climb included)."""
    out = [
        "--radius-m", repr(profile.radius_m), "--climb-m-s", repr(profile.climb_m_s),
        "--angle-max-deg", repr(profile.angle_max_deg),
        "--accel-m-s2", repr(profile.accel_m_s2), "--jerk-m-s3", repr(profile.jerk_m_s3),
        "--accel-z-m-s2", repr(profile.accel_z_m_s2),
        "--takeoff-delay-s", repr(profile.takeoff_delay_s),
        "--airframe-overhead", repr(profile.airframe_overhead),
    ]  # fmt: skip
    if profile.speed_cap_m_s is not None:
        out += ["--speed-cap-m-s", repr(profile.speed_cap_m_s)]
    return tuple(out)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LocalStub:
    """A ``sitl-stub`` subprocess; use as a context manager or call start()/stop()."""

    def __init__(
        self,
        *,
        speedup: float = 0.0,
        home: tuple[float, float, float] | None = None,
        speed_m_s: float | None = None,
        extra_args: tuple[str, ...] = (),
        idle_exit_s: float = 30.0,
        port: int | None = None,
        flight: FlightModel | None = None,
    ) -> None:
        """``flight``: the stub flies this model's timing law and vehicle profile (None: the
        stub's defaults, constant velocity)."""
        self.port = port or free_udp_port()
        self.args = ["--connect", f"udpin:127.0.0.1:{self.port}", "--speedup", f"{speedup:g}"]
        if home is not None:
            self.args += ["--home", ",".join(f"{v:.9f}" for v in home)]
        if speed_m_s is not None:
            self.args += ["--speed-m-s", f"{speed_m_s:g}"]
        if flight is not None:
            if flight.kinematics != "constant":
                self.args += ["--kinematics", flight.kinematics]
            self.args += list(profile_args(flight.profile))
            wind = flight.wind
            if not wind.calm:  # one steady wind: under "any" the worst is per leg, no one wind
                if wind.any_direction:
                    raise MavferryError(
                        f"wind {wind.words}: a stub flies one wind; give it as SPEED@FROM"
                    )
                self.args += ["--wind", f"{wind.speed_m_s!r}@{wind.from_deg!r}"]
        self.args += ["--exit-idle-s", f"{idle_exit_s:g}", "--parent-pid", str(os.getpid())]
        self.args += list(extra_args)
        self.proc: subprocess.Popen[bytes] | None = None
        self._log = tempfile.NamedTemporaryFile(  # noqa: SIM115 (lives as long as the stub)
            prefix="sitl-stub-", suffix=".log", delete=False
        )

    @property
    def url(self) -> str:
        """The ground side's connection string for this stub."""
        return f"udpout:127.0.0.1:{self.port}"

    @property
    def log_path(self) -> Path:
        """Where the stub's stderr goes."""
        return Path(self._log.name)

    def start(self, timeout: float = 15.0) -> LocalStub:
        """Start the process and wait until it says it is listening."""
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_stub", *self.args],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=self._log,
            env=env,
        )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                last = (self.log().strip().splitlines() or ["no output"])[-1]
                self._failed(f"sitl-stub exited at start: {last}")
            if "sitl-stub: sysid" in self.log():
                return self
            time.sleep(0.02)
        self._failed(f"sitl-stub did not start within {timeout:g} s")

    def _failed(self, why: str) -> NoReturn:
        """Stop the stub and remove its log (no ``with`` will: start is what failed)."""
        self.stop()
        self.log_path.unlink(missing_ok=True)
        raise MavferryError(why, exit_code=1)

    def log(self) -> str:
        """The stub's stderr so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        """Kill the process (if running) and reap it."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
        if self.proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(timeout=5)
        self._log.close()

    def __enter__(self) -> LocalStub:
        return self.start()

    def crash_report(self) -> str | None:
        """The stub's traceback when it ended by itself with a failure (an exception of its
        flight model), else None. Call it before :meth:`stop`: a stub we kill is no crash."""
        if self.proc is None or self.proc.poll() is None or self.proc.returncode == 0:
            return None
        rc = self.proc.returncode
        how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit status {rc}"
        log = self.log()
        at = log.find("sitl-stub: crashed")
        if at >= 0:
            return f"{log[at:].rstrip()} ({how})"
        return f"the stub exited ({how})"  # not its start-up banner, which says nothing here

    def __exit__(self, exc_type: object, exc: BaseException | None, *_: object) -> None:
        crash = self.crash_report()
        self.stop()
        self.log_path.unlink(missing_ok=True)
        if crash is not None:  # the real cause, not the silence the ground side saw after it
            raise MavferryError(f"the flight is void: {crash}", exit_code=1) from exc
