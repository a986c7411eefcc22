"""Issue 27 items 8 and 9: progress off a terminal is one line per stage; the pictures
keep every line and peak visible and say what a node's size means."""

from __future__ import annotations

import io
import math

import pytest

from mavferry.core import progress
from mavferry.core.route import Route
from mavferry.core.scenario import resolve_scenario
from mavferry.pipeline import plots


def test_off_a_terminal_a_stage_is_one_line(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr(progress.sys, "stderr", err)
    bar = progress.progress_bar(total=100, unit="ep", desc="td0 network1")
    for _ in range(100):
        bar.update(1)
        bar.set_postfix(eps="0.019", refresh=False)
    bar.close()
    bar.close()  # closing twice says it once
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith("td0 network1: 100/100 ep in ")
    assert lines[0].endswith("s (eps=0.019)") and "\r" not in err.getvalue()
    quiet = progress.progress_bar(total=3, unit="task", desc="sweep", enabled=False)
    quiet.update(3)
    quiet.close()
    assert len(err.getvalue().splitlines()) == 1


def test_on_a_terminal_it_is_a_bar(monkeypatch):
    monkeypatch.setattr(progress, "on_terminal", lambda stream=None: True)
    bar = progress.progress_bar(total=3, unit="ep", desc="x")
    assert type(bar).__name__ == "tqdm"
    bar.close()


def _keep_figure(monkeypatch):
    figs = []
    monkeypatch.setattr(plots.plt, "close", figs.append)
    return figs


def test_ad_over_time_shows_every_line_and_peak(tmp_path, monkeypatch):
    figs = _keep_figure(monkeypatch)
    window = 300.0
    starts = [k * window for k in range(12)]
    steady = [None, 90.0, 95.0, 92.0, 90.0, 91.0, 94.0, 93.0, 90.0, 92.0, 95.0, 91.0]
    peaky = [None, 100.0, 400.0, 120.0, 1500.0, 110.0, 100.0, 90.0, 95.0, 99.0, 97.0, 93.0]
    series = [{"controller": c, "start_s": starts, "ad_s": a, "ad_s_overall": 93.0}
              for c, a in (("fixed", steady), ("replan", steady), ("dqn", peaky))]  # fmt: skip
    section = {
        "series": {"window_s": window, "controllers": series, "knowledge": "beacons"},
        "traffic": {
            "sources": [{"node": "A", "factors": [], "breaks_s": []}],
            "outages": [],
            "period_starts_s": [],
            "model": "onoff",
        },
        "asked": {"controller": None},
        "warmup_s": 300.0,
        "hours": 1.0,
    }
    plots.ad_over_time(section, tmp_path / "a.png", title="t")
    ax = figs[0].axes[0]
    lo, hi = ax.get_ylim()
    assert lo <= 90.0 and hi >= 1500.0  # the dqn peak is inside
    lines = {ln.get_label().split(":")[0]: ln for ln in ax.get_lines()}
    styles = {(ln.get_linestyle(), ln.get_marker(), ln.get_linewidth()) for ln in lines.values()}
    assert len(styles) == 3  # replan on top of fixed still shows
    assert "the same as fixed" in lines["replan"].get_label()
    legend = ax.get_legend()
    figs[0].canvas.draw()
    assert legend.get_window_extent().y0 >= ax.get_window_extent().y1 - 1  # above the data


def test_route_map_explains_node_size(tmp_path, monkeypatch):
    figs = _keep_figure(monkeypatch)
    sc = resolve_scenario("network1")
    plots.route_map(sc, Route.parse("A,B,C,D,C,B"), tmp_path / "m.png", title="x" * 150)
    ax = figs[0].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "home" in labels
    assert [x for x in labels if "msg/s (area ∝ traffic)" in x] == [
        "node sending 0.15 msg/s (area ∝ traffic)",
        "node sending 0.45 msg/s (area ∝ traffic)",
    ]
    assert "\n" in ax.get_title()  # a long title wraps instead of running off the picture
    # each node's label sits away from its legs: B (between A and C) above it, D beyond C
    notes = {t.get_text().split("\n")[0]: t for t in ax.texts if "msg/s" in t.get_text()}
    assert notes["B"].xyann[1] > 0 and notes["D"].xyann[0] > 0
    assert not math.isnan(notes["A"].xyann[0])


@pytest.mark.parametrize("starts", [None, [65.8, 0.0]])
def test_fleet_map_draws(tmp_path, starts):
    sc = resolve_scenario("network1")
    r = Route.parse("A,B,C,D,C,B")
    path = plots.fleet_map(sc, [r, r], [0.0, 61.8], "shared", tmp_path / "f.png", starts_s=starts)
    assert path.read_bytes()[:4] == b"\x89PNG"
