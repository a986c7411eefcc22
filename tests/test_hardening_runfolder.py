"""Run folders: one run at a time, safe to interrupt (issue 25 item 6, issue 27 item 1).

Two ``mavferry run`` into one folder used to interleave their files; a Ctrl-C exited
130 with nothing printed and left a half-written folder that a plain rerun refused.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavferry.cli import main
from mavferry.core.errors import MavferryError
from mavferry.core.runfolder import LOCK_NAME, claim_run_folder

ROOT = Path(__file__).resolve().parent.parent
FILES = ("report.json", "metrics.json")


def test_a_second_claim_is_refused_while_the_first_holds(tmp_path):
    with claim_run_folder(tmp_path / "r", FILES, force=False) as first:
        assert not first.incomplete
        with (
            pytest.raises(
                MavferryError, match=r"another mavferry run is writing this folder now \(pid "
            ),
            claim_run_folder(tmp_path / "r", FILES, force=True),
        ):
            pass  # pragma: no cover
    assert not (tmp_path / "r" / LOCK_NAME).exists()


def test_an_interrupted_folder_is_replaced_without_force_a_complete_one_is_not(tmp_path):
    out = tmp_path / "r"
    with pytest.raises(KeyboardInterrupt), claim_run_folder(out, FILES, force=False):
        (out / "metrics.json").write_text("half")
        raise KeyboardInterrupt
    assert (out / LOCK_NAME).exists()  # the mark of a run that did not finish
    with claim_run_folder(out, FILES, force=False) as again:
        assert again.incomplete
        (out / "metrics.json").write_text("{}")
        (out / "report.json").write_text("{}")
    assert not (out / LOCK_NAME).exists()
    with (  # complete now
        pytest.raises(
            MavferryError, match=r"already exists \(an earlier complete run .* use --force"
        ),
        claim_run_folder(out, FILES, force=False),
    ):
        pass  # pragma: no cover
    with claim_run_folder(out, FILES, force=True) as forced:
        assert not forced.incomplete


def test_a_reported_failure_leaves_a_complete_folder(tmp_path):
    out = tmp_path / "r"
    with (
        pytest.raises(MavferryError, match="route refused"),
        claim_run_folder(out, FILES, force=False),
    ):
        (out / "metrics.json").write_text("{}")
        raise MavferryError("route refused", exit_code=1)
    assert not (out / LOCK_NAME).exists()


def test_an_interrupted_folder_still_refuses_a_symlink(tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / LOCK_NAME).write_text("pid 1\n")  # left by a run that died
    (out / "report.json").symlink_to(tmp_path / "elsewhere")
    with (
        pytest.raises(MavferryError, match="is a symbolic link"),
        claim_run_folder(out, FILES, force=False),
    ):
        pass  # pragma: no cover


def _start_run(out: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [
        sys.executable,
        "-m",
        "mavferry",
        "run",
        "network1",
        "--out",
        str(out),
        "--episodes",
        "400",
    ]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


@pytest.mark.slow
def test_ctrl_c_says_interrupted_and_a_plain_rerun_replaces_the_folder(tmp_path, capsys):
    out = tmp_path / "run"
    proc = _start_run(out)
    try:
        deadline = time.monotonic() + 60
        while not (out / LOCK_NAME).exists():  # the folder is taken: training has begun
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        # a second run into the folder meanwhile is refused at once, nothing written
        with pytest.raises(SystemExit) as exc:
            main(["run", "network1", "--out", str(out), "--episodes", "5"])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and "another mavferry run is writing this folder now" in err
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr[-2000:]
    assert stderr.rstrip().splitlines()[-1] == "mavferry: interrupted"
    assert (out / LOCK_NAME).exists() and not (out / "report.md").exists()
    with pytest.raises(SystemExit) as exc:  # no --force needed: the folder is incomplete
        main(
            [
                "run",
                "network1",
                "--out",
                str(out),
                "--episodes",
                "40",
                "--battery",
                "none",
                "--laps",
                "3",
            ]
        )
    assert exc.value.code in (0, None), capsys.readouterr().err[-2000:]
    assert (out / "report.md").exists() and not (out / LOCK_NAME).exists()
    with pytest.raises(SystemExit) as exc:  # complete: --force again
        main(["run", "network1", "--out", str(out), "--episodes", "5"])
    assert (
        exc.value.code == 2 and "already exists (an earlier complete run" in capsys.readouterr().err
    )
