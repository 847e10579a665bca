"""AtomicOutput's temporaries after an interrupt (io.outputs.discard_uncommitted): an interrupt
between an output's creation and its ``with`` left the temporary behind (test_signals'
invert-while-writing case, seen in CI); an interrupted command now removes every uncommitted,
non-recording temporary of its process before it leaves."""
from __future__ import annotations

import signal

from roadcalc_ros.io.outputs import AtomicOutput, _LIVE, _signals_held, discard_uncommitted


def _temps(d):
    return sorted(p.name for p in d.iterdir() if p.name.endswith(".tmp"))


def test_uncommitted_temporaries_removed_recordings_and_committed_outputs_kept(tmp_path):
    plain = AtomicOutput(tmp_path / "a")            # no with: as if interrupted before it
    rec = AtomicOutput(tmp_path / "r", recording=True)
    done = AtomicOutput(tmp_path / "c")
    done.path.write_text("x")
    done.commit()
    assert len(_temps(tmp_path)) == 2 and plain in _LIVE and rec in _LIVE
    discard_uncommitted()
    left = _temps(tmp_path)
    assert len(left) == 1 and left[0].startswith(".r."), left     # the recording's, for repair
    assert (tmp_path / "c").read_text() == "x" and not (tmp_path / "a").exists()
    rec.discard()
    assert _temps(tmp_path) == []


def test_signals_are_held_while_the_temporary_is_created():
    with _signals_held():
        held = signal.pthread_sigmask(signal.SIG_BLOCK, set())
    after = signal.pthread_sigmask(signal.SIG_BLOCK, set())
    assert {signal.SIGINT, signal.SIGTERM} <= set(held)
    assert signal.SIGINT not in after and signal.SIGTERM not in after
