"""While a user waits: the progress bars of `synthesize` (regions included), and Ctrl-C on
the command."""

import os
import signal
import subprocess
import sys
import time

import jaxgrasp as jg

# Three frictional fingers on the knight: slow enough (a fraction of a second a restart) that a
# bar appears and that Ctrl-C arrives while restarts are running.
SLOW = jg.ContactModel(3, mu=0.5, cone_edges=8)


def test_progress_bar_counts_restarts_on_stderr(knight, capsys, monkeypatch):
    from jaxgrasp._src import progress

    monkeypatch.setattr(progress, "DELAY_S", 0.0)  # a bar even if the run is quick
    counted = []
    update = progress.report

    def spy(done):  # what the loops report, as the bar receives it
        counted.append((progress._OPEN[-1].desc, done) if progress._OPEN else None)
        update(done)

    monkeypatch.setattr(progress, "report", spy)
    res = jg.synthesize(knight, SLOW, restarts=4, seed=0, progress=True, regions=(0.5,))
    assert res.fc.found.all()
    steps = sorted(c for c in counted if c[0] != "Contact regions")
    assert steps == [("Algorithm 1", 1)] * 4 + [("Algorithm 2", 1)] * 4
    assert sum(done for desc, done in counted if desc == "Contact regions") == 4
    err = capsys.readouterr().err
    assert "Algorithm 1" in err and "/4 [" in err and "restart" in err


def test_no_progress_bar_by_default(knight, capsys):
    jg.synthesize(knight, SLOW, restarts=2, seed=0, max_iter_opt=2)
    assert capsys.readouterr().err == ""


def test_command_is_quiet_when_stderr_is_not_a_terminal(tmp_path):
    args = ["synth", "knight", "--mu", "0.5", "--fingers", "3", "--restarts", "2"]
    proc = subprocess.run(
        [sys.executable, "-m", "jaxgrasp", *args], capture_output=True, text=True, cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert "%|" not in proc.stderr and "restart/s" not in proc.stderr


def test_ctrl_c_stops_with_one_line_status_130_and_no_result_file(tmp_path):
    # "ready" once the library is imported, so that the signal meets the run, not the import.
    start = "import jaxgrasp._src.cli as cli; print('ready', flush=True); cli.entry()"
    args = [
        "synth",
        "knight",
        "--mu",
        "0.5",
        "--fingers",
        "3",
        "--restarts",
        "400",
        "--out",
        "result.json",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-c", start, *args],
        cwd=tmp_path,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(3)  # into Algorithm 1 or 2 (the 400 restarts take minutes)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["jaxgrasp: interrupted: no result file written"]
    assert os.listdir(tmp_path) == []  # no result.json, no temporary file
