"""Which rclpy executor a run gets (issue 12, nodes/entry.make_executor)."""
from __future__ import annotations

import pytest
import rclpy

from roadcalc_ros.nodes import entry


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("env,burst,kind", [
    (None, True, "EventsExecutor"), (None, False, "EventsExecutor"),
    ("auto", True, "EventsExecutor"), ("auto", False, "EventsExecutor"),
    ("events", False, "EventsExecutor"), ("events", True, "EventsExecutor"),
    ("default", True, "SingleThreadedExecutor"), (" Default ", False, "SingleThreadedExecutor")])
def test_executor_by_environment_and_pace(env, burst, kind, context, monkeypatch):
    if env is None:
        monkeypatch.delenv("ROADCALC_EXECUTOR", raising=False)
    else:
        monkeypatch.setenv("ROADCALC_EXECUTOR", env)
    ex = entry.make_executor(context, burst=burst)
    try:
        assert type(ex).__name__ == kind      # rclpy.experimental.EventsExecutor is a factory
    finally:
        ex.shutdown()


def test_unknown_executor_is_refused_naming_the_variable(context, monkeypatch):
    monkeypatch.setenv("ROADCALC_EXECUTOR", "multi")
    with pytest.raises(ValueError, match=r"ROADCALC_EXECUTOR: 'multi', expected one of auto, "
                                         r"events, default"):
        entry.make_executor(context)


def test_run_nodes_asks_for_the_pace_after_building(context, monkeypatch):
    """``burst`` may be a callable: ``pipeline`` knows its rate only once its parameters are read
    in ``build``."""
    monkeypatch.delenv("ROADCALC_EXECUTOR", raising=False)
    seen, order = [], []
    real = entry.make_executor

    def spy(ctx, burst=False):
        seen.append(burst)
        return real(ctx, burst=burst)

    monkeypatch.setattr(entry, "make_executor", spy)
    rate = [1.0]

    def build(context):
        order.append("build")
        rate[0] = 0.0
        return []

    # no node finishes: run_nodes gives up after the timeout (status 1); only the order counts
    entry.run_nodes(build, prog="t", context=context, timeout=0.1,
                    burst=lambda: order.append("pace") or rate[0] == 0)
    assert order == ["build", "pace"] and seen == [True]


def test_events_executor_with_captured_stderr(context, capsys, monkeypatch):
    """rclpy's EventsExecutor enables faulthandler on sys.stderr; a captured stderr without a
    file descriptor (capsys; found: `roadcalc run` called in-process failed with 'fileno')."""
    import io
    import sys
    monkeypatch.delenv("ROADCALC_EXECUTOR", raising=False)
    with pytest.raises(io.UnsupportedOperation):
        sys.stderr.fileno()
    captured = sys.stderr
    ex = entry.make_executor(context, burst=True)
    try:
        assert type(ex).__name__ == "EventsExecutor"
        assert sys.stderr is captured                   # the captured stderr put back
    finally:
        ex.shutdown()
