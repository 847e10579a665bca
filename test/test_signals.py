"""Issue 14: SIGINT, SIGTERM and SIGKILL at several moments of `roadcalc run`, `roadcalc replay`,
a standalone `recorder_node` and `roadcalc invert`.

SIGINT/SIGTERM: exit 130/143, no traceback, a finalised bag marked partial (or, before the first
window, nothing at the output). SIGKILL: nothing at the output; a recording's temporary stays for
`roadcalc repair`, an offline command's is removed by the next run (and reported).
Moments are found from what the process says or writes, never from fixed sleeps.
"""
from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS
from roadcalc_ros.io.bags import PARTIAL_KEY, read_drive, read_topic_arrays
from test_processes import LineWatcher, ros2_run_argv

pytestmark = [pytest.mark.dds, pytest.mark.processes]
REPO = Path(__file__).resolve().parents[1]
STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}


@pytest.fixture
def env(tmp_path):
    e = dict(os.environ)
    e["AMENT_PREFIX_PATH"] = e.get("AMENT_PREFIX_PATH") or sys.prefix
    e["ROS_LOG_DIR"] = str(tmp_path / "roslog")
    return e


def roadcalc(*args, env):
    return subprocess.Popen([sys.executable, "-m", "roadcalc_ros.cli", *map(str, args)], cwd=REPO,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def temporaries(out: Path) -> list[Path]:
    return sorted(out.parent.glob(f".{out.name}.*.tmp"))


def wait_until(cond, timeout: float, proc=None) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        if proc is not None and proc.poll() is not None:
            return cond()
        time.sleep(0.02)
    return cond()


def recording_started(out: Path, size: int = 0) -> bool:
    """The recorder opened its bag (first window arrived: its temporary holds the MCAP file) and
    wrote more than ``size`` bytes to it (rosbags flushes 1 MB chunks)."""
    for t in temporaries(out):
        f = t / out.name / f"{out.name}.mcap"
        try:
            if f.stat().st_size >= size:
                return True
        except OSError:
            pass
    return False


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def assert_partial_prefix(out: Path, source: Path, reason: str, topics=("wrench",)):
    meta = (out / "metadata.yaml").read_text()
    assert PARTIAL_KEY in meta and reason in meta, meta
    from roadcalc_ros.io.truth import bag_topics

    d = read_drive(source)
    present = [w for w in WHEELS if f"/spindle/{w}/wrench" in bag_topics(out)]
    assert present, meta
    for w in present:
        t, _ = read_topic_arrays(out, f"/spindle/{w}/wrench")
        assert 0 < len(t) <= d.n
        np.testing.assert_array_equal(t, d.t[: len(t)])        # every sample so far, in order


def no_traceback(text: str):
    assert "Traceback" not in text and "RuntimeError" not in text, text


@pytest.mark.parametrize("sig,moment", [(signal.SIGTERM, "start-up"),
                                        (signal.SIGTERM, "mid-stream"),
                                        (signal.SIGINT, "finishing")])
def test_run_signals(sig, moment, ref_bag, tmp_path, env):
    out = tmp_path / "run"
    proc = roadcalc("run", ref_bag, "-o", out, "--rate", "1.0", "--no-check", "--verbose", env=env)
    log = LineWatcher(proc)
    if moment == "start-up":      # nodes built, no window yet
        assert log.wait_for("recording 12 streams", 300), log.text()
    elif moment == "mid-stream":
        assert wait_until(lambda: recording_started(out, 1 << 20), 300, proc), log.text()
    else:                         # the replay reports its end: the recorder is finalising
        assert log.wait_for("replayed 10001 samples", 300), log.text()
    proc.send_signal(sig)
    status = proc.wait(timeout=120)
    text = log.text()
    no_traceback(text)
    if moment == "finishing":
        assert status in (0, STATUS[sig]), text
        d = read_drive(out) if status == 0 else None
        assert status != 0 or d.partial is None
        if status:
            assert_partial_prefix(out, ref_bag, "interrupted")
    elif moment == "start-up":
        assert status == STATUS[sig], text
        assert not out.exists()               # nothing recorded: nothing written
    else:
        assert status == STATUS[sig], text
        assert_partial_prefix(out, ref_bag, "SIGTERM")
    assert temporaries(out) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_replay_signal_mid_stream(sig, ref_bag, tmp_path, env):
    out = tmp_path / "rep"
    proc = roadcalc("replay", ref_bag, "-o", out, "--rate", "1.0", "--verbose", env=env)
    log = LineWatcher(proc)
    assert wait_until(lambda: recording_started(out), 300, proc), log.text()
    proc.send_signal(sig)
    assert proc.wait(timeout=120) == STATUS[sig], log.text()
    no_traceback(log.text())
    assert_partial_prefix(out, ref_bag, "interrupted")
    assert temporaries(out) == []


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_standalone_recorder_signal(sig, synthetic_bag, tmp_path, env):
    """SIGTERM: finalised partial bag (config/recorder_node.yaml's promise); SIGKILL: nothing at
    the output, the temporary left for repair, which recovers a prefix of the drive."""
    out = tmp_path / "rec"
    ns = f"__ns:=/sigrec_{os.getpid()}_{int(sig)}"
    rec = subprocess.Popen(ros2_run_argv("recorder_node", "-r", ns, "-p", f"output:={out}"),
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    rec_log = LineWatcher(rec)
    assert rec_log.wait_for("recording 4 streams", 300), rec_log.text()
    rep = subprocess.Popen(ros2_run_argv("replay_node", "-r", ns, "-p", f"bag:={synthetic_bag}",
                                         "-p", "window:=10", "-p", "rate:=0.25"),
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_until(lambda: recording_started(out), 300, rec), rec_log.text()
        t_sig = time.monotonic()
        rec.send_signal(sig)
        status = rec.wait(timeout=120)
        t_exit = time.monotonic() - t_sig
    finally:
        rep.kill()
        rep_err = rep.communicate()[1]
    if sig == signal.SIGKILL:
        assert status == -9
        assert not out.exists()
        tmps = temporaries(out)
        assert len(tmps) == 1 and (tmps[0] / ".recording").exists()
        return
    assert status == 143, rec_log.text()
    no_traceback(rec_log.text())
    assert "PARTIAL" in rec_log.text(), (t_exit, rec_log.text(), rep_err)
    assert_partial_prefix(out, synthetic_bag, "SIGTERM")
    assert temporaries(out) == []


@pytest.mark.parametrize("sig,moment", [(signal.SIGTERM, "computing"), (signal.SIGINT, "writing"),
                                        (signal.SIGKILL, "writing")])
def test_invert_signals(sig, moment, ref_bag, tmp_path, env):
    out = tmp_path / "inv"
    if moment == "computing":     # imports done, inversion running (CPU time, not wall time):
        # the moment is 60 % of a whole invert's CPU here (measured first: the invert keeps getting
        # faster, a fixed CPU threshold would be passed only after it has finished)
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        whole = roadcalc("invert", ref_bag, "-o", tmp_path / "whole", env=env)
        whole_err = whole.communicate(timeout=300)[1]
        assert whole.returncode == 0, whole_err
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_whole = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        proc = roadcalc("invert", ref_bag, "-o", out, env=env)
        assert wait_until(lambda: cpu_seconds(proc.pid) > 0.6 * cpu_whole, 300, proc)
    else:
        proc = roadcalc("invert", ref_bag, "-o", out, env=env)
        assert wait_until(lambda: bool(temporaries(out)), 300, proc)
    proc.send_signal(sig)
    status = proc.wait(timeout=120)
    err = proc.stderr.read()
    assert not out.exists()
    if sig == signal.SIGKILL:
        assert status == -9
        assert len(temporaries(out)) == 1                # left behind by the killed process ...
        from roadcalc_ros.io.outputs import clean_stale
        said = []
        clean_stale(out, say=said.append)                # ... removed by the next output there
        assert len(said) == 1 and "removed" in said[0] and temporaries(out) == []
        return
    assert status == STATUS[sig], err
    no_traceback(err)
    assert len(err.strip().splitlines()) == 1, err
    assert temporaries(out) == []


def test_run_sigkill_leaves_nothing_at_the_output_and_repair_recovers(ref_bag, tmp_path, env):
    """SIGKILL mid-stream: nothing at -o; the recording's temporary is kept (the next output
    there says so) and `roadcalc repair` gets back every message that reached the disk."""
    out = tmp_path / "run"
    proc = roadcalc("run", ref_bag, "-o", out, "--rate", "2.0", "--no-check", env=env)
    log = LineWatcher(proc)
    assert wait_until(lambda: recording_started(out, 3 << 20), 300, proc), log.text()
    proc.kill()
    assert proc.wait(timeout=60) == -9
    assert not out.exists()
    (tmp,) = temporaries(out)
    assert (tmp / ".recording").exists()
    from roadcalc_ros.io.outputs import clean_stale
    said = []
    clean_stale(out, say=said.append)
    assert len(said) == 1 and "roadcalc repair" in said[0] and tmp.exists()
    rep = subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", "repair", str(tmp / out.name),
                          "-o", str(tmp_path / "rescued")], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=300)
    assert rep.returncode == 0, rep.stderr
    back = tmp_path / "rescued"
    assert "repaired by roadcalc repair" in (back / "metadata.yaml").read_text()
    assert_partial_prefix(back, ref_bag, "MCAP truncated")


def test_a_signal_inside_an_import_is_raised_after_it(tmp_path):
    """SIGTERM/SIGINT while the main thread is inside the import machinery is held back until
    it is out (raised there it can be swallowed by a module lock's weakref callback and leave
    the global import lock held: an invert hung when the kernel loader imported at the same
    time); then it unwinds as Terminated / KeyboardInterrupt."""
    (tmp_path / "slow_mod.py").write_text(
        "import os, signal, time\n"
        "os.kill(os.getpid(), signal.SIGNUM)\n"
        "time.sleep(0.2)\n"
        "DONE = True\n")
    for signum, expect in ((signal.SIGTERM, "Terminated"), (signal.SIGINT, "KeyboardInterrupt")):
        (tmp_path / f"mod_{signum}.py").write_text(
            (tmp_path / "slow_mod.py").read_text().replace("SIGNUM", signum.name))
        code = (
            "import signal, sys, time\n"
            f"sys.path.insert(0, {str(tmp_path)!r})\n"
            "from roadcalc_ros import cli\n"
            f"signal.signal(signal.{signum.name}, cli._on_signal)\n"
            "try:\n"
            f"    import mod_{signum} as m\n"
            "    print('imported', m.DONE, flush=True)\n"
            "    time.sleep(5)\n"
            "    print('not raised')\n"
            "except BaseException as e:\n"
            "    print('raised', type(e).__name__)\n")
        p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                           timeout=60)
        assert p.stdout.split() == ["imported", "True", "raised", expect], (p.stdout, p.stderr)


def test_main_forgets_a_deferred_signal_and_restores_the_alarm_handler(tmp_path):
    """After an offline command (here one refused with exit 2) no signal deferred by
    `_on_signal` may be raised later by its re-check alarm — outside main's handlers a
    KeyboardInterrupt would end the process by SIGINT (status -2) instead of 130 — and the
    SIGALRM handler is what it was before."""
    from roadcalc_ros import cli

    before = signal.getsignal(signal.SIGALRM)
    cli._deferred = signal.SIGINT                 # as if a signal had come inside an import
    signal.signal(signal.SIGALRM, cli._on_alarm)
    try:
        status = cli.main(["invert", str(tmp_path / "missing"), "-o", str(tmp_path / "out")])
        assert status == 2
        assert cli._deferred is None
        assert signal.getsignal(signal.SIGALRM) is cli._on_alarm   # main found it installed
    finally:
        cli._deferred = None
        signal.signal(signal.SIGALRM, before)
