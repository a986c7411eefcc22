"""``mavferry fly``: the online ferry flown on the stub, one leg per mission rewrite (issue 18)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mavferry.cli import main
from mavferry.core.scenario import load_scenario
from mavferry.dtn.online import Knowledge
from mavferry.pipeline.fly import fly_online
from mavferry.pipeline.validate import FlyOptions

pytestmark = pytest.mark.sitl


def test_fixed_flight_delivers_what_the_simulator_predicts(missions_dir):
    """Same seed, same controller: the flown AD is within 2 % of the simulator's. network4's
    legs (60-130 s) dwarf the hover of each upload (~0.25 s here); see docs/adaptive.md for
    network1's 20 s legs."""
    sc = load_scenario(missions_dir / "network4.toml")
    rep = fly_online(sc, "fixed", Knowledge("full"), duration_s=3600.0)
    assert abs(rep.error) <= 0.02, (rep.flown.ad_s, rep.predicted.ad_s)
    assert rep.legs == rep.flown.decisions and 0 <= rep.overhead_s < 1.0
    assert (
        rep.flown.visit_nodes[: len(rep.predicted.visit_nodes) - 2]
        == rep.predicted.visit_nodes[:-2]
    )
    assert rep.flown.delivery_ratio > 0.8


def test_td0_flies_on_beliefs_and_the_cli_reports(tmp_path, missions_dir, capsys):
    from mavferry.learners import td0

    sc = load_scenario(missions_dir / "network1-onoff.toml")
    td0.train(td0.TD0Config(episodes=10, seed=0), sc).agent.save(tmp_path)
    argv = ["fly", "network1-onoff", "--controller", "td0", "--knowledge", "beacons",
            "--from", str(tmp_path), "--duration-s", "900", "--json"]  # fmt: skip
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr().out
    assert exc.value.code in (0, None)
    data = json.loads(out)
    assert data["controller"] == "td0" and data["knowledge"] == "beacons" and data["legs"] > 20
    # a state-feedback policy's decisions follow the flown times, so its flight may part from
    # the simulated one: the two ADs agree within their confidence intervals
    gap = abs(data["ad_s"] - data["predicted_ad_s"])
    assert np.isfinite(data["ad_s"]) and gap <= data["ad_ci95_s"] + data["predicted_ad_ci95_s"]


def test_no_autopilot_is_one_line_exit_1(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["fly", "network1", "--connect", "udpout:127.0.0.1:9", "--timeout-s", "1"])
    err = capsys.readouterr().err
    assert exc.value.code == 1 and err.count("\n") == 1 and "no heartbeat" in err


@pytest.mark.slow  # ~20 s: the RTL it tries on a silent link waits out the command retries
def test_a_lost_link_ends_the_flight_with_one_clear_error(start_stub, missions_dir):
    """The autopilot goes silent after three legs (frozen with SIGSTOP): no telemetry for
    ``idle_timeout_s`` ends the flight with an error naming where it stopped (RTL is tried;
    nothing hangs)."""
    import os
    import signal

    from mavferry.core.errors import MavferryError

    sc = load_scenario(missions_dir / "network1.toml")
    stub = start_stub(home=(sc.home_lat_deg, sc.home_lon_deg, 0.0), speed_m_s=sc.uav.speed_m_s)
    visits: list[str] = []

    def on_visit(node: str, t: float) -> None:
        visits.append(node)
        if len(visits) == 4:
            os.kill(stub.proc.pid, signal.SIGSTOP)

    try:
        with pytest.raises(MavferryError) as exc:
            fly_online(sc, "fixed", Knowledge("full"), FlyOptions(connect=stub.url, idle_timeout_s=2.0),
                       duration_s=3600.0, on_visit=on_visit)  # fmt: skip
    finally:
        os.kill(stub.proc.pid, signal.SIGCONT)
    text = str(exc.value)
    assert exc.value.exit_code == 1 and "\n" not in text
    assert (
        "online flight ended at traffic time" in text
        and "after 3 legs" in text
        and "RTL sent" in text
    )


def test_a_wait_is_held_by_the_vehicle(missions_dir, monkeypatch):
    """A controller that waits once: the vehicle holds over the node (whole seconds), and
    the traffic clock advances by the time it really spent there, not by a wait it never
    flew (the next leg keeps its full flown duration)."""
    from mavferry.pipeline import fly as fly_mod

    real = fly_mod.make_controller

    class WaitsOnce:
        def __init__(self, inner):
            self.inner, self.waited = inner, False
            self.name = inner.name

        def reset(self, sim):
            self.inner.reset(sim)

        def decide(self, b):
            if not self.waited:
                self.waited = True
                return b.pos
            return self.inner.decide(b)

    def controller(*args, **kwargs):
        ctl, info = real(*args, **kwargs)
        return WaitsOnce(ctl), info

    monkeypatch.setattr(fly_mod, "make_controller", controller)
    sc = load_scenario(missions_dir / "network4.toml")
    rep = fly_online(sc, "fixed", Knowledge("full"), duration_s=1200.0)
    assert rep.flown.decisions == rep.legs + 1  # the wait is a decision, not a leg
    # the flown run spent at least the wait (rounded up) at the first node before its first
    # leg, so its clock is not behind the prediction's, which waited exactly wait_s
    assert abs(rep.error) <= 0.05, (rep.flown.ad_s, rep.predicted.ad_s)
    f, p = rep.flown, rep.predicted
    assert f.visit_nodes[:3] == p.visit_nodes[:3] and f.visit_nodes[0] == f.visit_nodes[1]
    # the held wait and the first leg after it, each as long as predicted (within 1 %)
    for k in (1, 2):
        flown = f.visit_times_s[k] - f.visit_times_s[k - 1]
        planned = p.visit_times_s[k] - p.visit_times_s[k - 1]
        assert flown == pytest.approx(planned, rel=0.01), (k, flown, planned)


def test_the_oracle_is_planned_on_the_legs_flown(missions_dir, monkeypatch):
    """Under ``multicopter`` the online ferry flies stop-to-stop legs: the oracle cycle (the
    fixed controller, the rollout's base) is searched on those, not on d/v + hover; under
    ``constant`` on the scenario's own legs (the oracle it has already, as
    tests/test_online.py checks). Stopped before any stub starts."""
    from mavferry.dtn.online import stop_to_stop_legs
    from mavferry.pipeline import fly as fly_mod
    from mavferry.timing.flight import scenario_flight

    asked = []

    class Planned(Exception):
        pass

    def planned(scenario, legs=None):
        asked.append(legs)
        raise Planned

    monkeypatch.setattr(fly_mod, "oracle_cycle", planned)
    sc = load_scenario(missions_dir / "network1-onoff.toml")
    for kinematics in ("multicopter", "constant"):
        with pytest.raises(Planned):
            fly_online(sc, "fixed", Knowledge("full"), duration_s=600.0, kinematics=kinematics)
    want = stop_to_stop_legs(sc, scenario_flight(sc, "multicopter"))
    assert np.array_equal(asked[0], want) and not np.array_equal(want, sc.leg_time_s)
    assert np.array_equal(asked[1], sc.leg_time_s)
