"""Entry points of the executables (``ros2 run roadcalc_ros <exe>``) and the in-process runner.

Each executable builds its node(s) from ``--ros-args`` parameters, spins until every node's
``done`` future is set (replay: final window sent; recorder: bag finalised), and exits 0, or 1
when a node reports a failure, or 2 with one line on stderr for bad parameters or input.
SIGINT/SIGTERM shut the context down; recorders finalise their bags on the way out.
"""
from __future__ import annotations

import math

import sys
import time
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
    ParameterUninitializedException,
)
from rclpy.utilities import remove_ros_args

USER_ERRORS = (ValueError, OSError, ParameterException, InvalidParameterTypeException,
               InvalidParameterValueException, ParameterUninitializedException)


def run_nodes(build: Callable[..., Sequence], *, prog: str, argv: Sequence[str] | None = None,
              context=None, timeout: float | None = None) -> int:
    """Create the nodes with ``build(context=...)``, spin them, tidy up; return the exit status."""
    argv = list(sys.argv if argv is None else argv)
    own_context = context is None
    if own_context:
        context = rclpy.Context()
        rclpy.init(args=argv, context=context)
        extra = remove_ros_args(argv)[1:]
        if extra:
            print(f"{prog}: error: unexpected arguments {' '.join(extra)!r} "
                  f"(use --ros-args -p name:=value or --params-file FILE)", file=sys.stderr)
            rclpy.try_shutdown(context=context)
            return 2
    nodes: list = []
    status = 0
    executor = None
    try:
        try:
            nodes = list(build(context=context))
        except USER_ERRORS as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor(context=context)
        for n in nodes:
            executor.add_node(n)
        # nodes with a `done` future finish (replay, recorder); the others (vehicle, inversion,
        # batcher) serve one drive after another until shut down
        futures = [n.done for n in nodes if getattr(n, "done", None) is not None]
        t_end = None if timeout is None else time.monotonic() + timeout
        while context.ok() and not (futures and all(f.done() for f in futures)):
            executor.spin_once(timeout_sec=0.1)
            if t_end is not None and time.monotonic() > t_end:
                print(f"{prog}: error: not finished after {timeout} s", file=sys.stderr)
                status = 1
                break
        if not context.ok():  # shut down from outside (SIGINT/SIGTERM through rclpy's handler)
            status = 130
        for f in futures:
            if f.done() and not f.result()[0]:
                status = status or 1
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 130
    finally:
        for n in nodes:
            close = getattr(n, "close", None)
            if close is not None:
                try:
                    close("interrupted before the end of the drive" if status == 130 else None)
                except Exception as exc:  # finalising must not hide the original status
                    print(f"{prog}: error while finalising {n.get_name()}: {exc}", file=sys.stderr)
                    status = status or 1
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for n in nodes:
            n.destroy_node()
        if own_context:
            rclpy.try_shutdown(context=context)
    return status


def replay_node(argv=None) -> int:
    from roadcalc_ros.nodes.replay import ReplayNode
    return run_nodes(lambda context: [ReplayNode(context=context)], prog="replay_node", argv=argv)


def recorder_node(argv=None) -> int:
    from roadcalc_ros.nodes.recorder import RecorderNode
    return run_nodes(lambda context: [RecorderNode(context=context)], prog="recorder_node", argv=argv)


def vehicle_node(argv=None) -> int:
    from roadcalc_ros.nodes.vehicle import VehicleNode
    return run_nodes(lambda context: [VehicleNode(context=context)], prog="vehicle_node", argv=argv)


def inversion_node(argv=None) -> int:
    from roadcalc_ros.nodes.inversion import InversionNode
    return run_nodes(lambda context: [InversionNode(context=context)], prog="inversion_node", argv=argv)


def batcher_node(argv=None) -> int:
    from roadcalc_ros.nodes.batcher import BatcherNode
    return run_nodes(lambda context: [BatcherNode(context=context)], prog="batcher_node", argv=argv)


def build_suite(context, *, bag: str, output: str, namespace: str = "", window: int = 50,
                rate: float = 0.0, vehicle: str = "ref", surrogate: str = "",
                reference_bag: str | None = None, overwrite: bool = False,
                start_offset: float = 0.0, duration: float = 0.0, guide: str = "auto",
                max_ahead: int | None = None) -> list:
    """The node suite in one process: replay -> vehicle -> four inversions -> recorder.

    The recorder writes what ``roadcalc invert`` writes (wrench, state and profile topics). In
    burst mode the replay is paced by the progress of all six consumers. ``guide`` is the
    vehicle node's (``auto``: the drive's sensors, else its truth). Default ``max_ahead``: 2000
    samples, and with sensor guidance at least the estimator's start window (imu / wheels: its
    first guidance row needs ``start_window`` seconds of data) plus two windows - the credit
    must cover the whole pipeline's lag, or the replay would wait for progress that cannot come.
    """
    from rclpy.parameter import Parameter as P

    from roadcalc_ros.nodes.inversion import InversionNode
    from roadcalc_ros.nodes.recorder import RecorderNode, default_topics
    from roadcalc_ros.nodes.replay import ReplayNode
    from roadcalc_ros.nodes.vehicle import VehicleNode

    kw = dict(context=context, namespace=namespace)
    common = [P("vehicle", value=vehicle), P("surrogate", value=surrogate)]
    nodes = [RecorderNode(**kw, parameter_overrides=[
        P("output", value=str(output)), P("overwrite", value=overwrite),
        P("topics", value=default_topics(("wrench", "state", "profile")))])]
    nodes.append(VehicleNode(**kw, parameter_overrides=common + [
        P("reference_bag", value=str(bag if reference_bag is None else reference_bag)),
        P("guide", value=str(guide))]))
    if max_ahead is None:
        from roadcalc_ros.core.method.estimate import estimator_config
        from roadcalc_ros.io.bags import read_drive
        from roadcalc_ros.io.sensors import sensor_topics_in
        from roadcalc_ros.io.truth import bag_topics
        max_ahead = 2000
        if sensor_topics_in(bag_topics(bag)) and guide != "truth":
            h = read_drive(bag).sample_period
            lag = int(math.ceil(float(estimator_config()["start_window"]) / h)) + 2 * int(window)
            max_ahead = max(max_ahead, lag + 100)
    nodes += [InversionNode(**kw, wheel=w, parameter_overrides=common) for w in ("fl", "fr", "rl", "rr")]
    nodes.append(ReplayNode(**kw, parameter_overrides=[
        P("bag", value=str(bag)), P("window", value=int(window)), P("rate", value=float(rate)),
        P("start_offset", value=float(start_offset)), P("duration", value=float(duration)),
        P("pace", value=len(nodes)), P("wait_for_subscribers", value=1),
        P("max_ahead", value=int(max_ahead)), P("sensors", value=guide != "truth")]))
    return nodes


def pipeline(argv=None) -> int:
    """``pipeline``: the composed suite; parameters ``bag``, ``output`` (+ window, rate, vehicle,
    surrogate, overwrite, start_offset, duration, guide) from ``--ros-args -p name:=value``."""
    import rclpy
    from rclpy.parameter import Parameter

    def build(context):
        probe = rclpy.create_node("pipeline_args", context=context,
                                  allow_undeclared_parameters=True,
                                  automatically_declare_parameters_from_overrides=True)
        get = lambda n, d: probe.get_parameter_or(n, Parameter(n, value=d)).value  # noqa: E731
        kw = dict(bag=get("bag", ""), output=get("output", ""), window=get("window", 50),
                  rate=get("rate", 1.0), vehicle=get("vehicle", "ref"), surrogate=get("surrogate", ""),
                  overwrite=get("overwrite", False), start_offset=float(get("start_offset", 0.0)),
                  duration=float(get("duration", 0.0)), guide=str(get("guide", "auto")))
        probe.destroy_node()
        if not kw["bag"] or not kw["output"]:
            raise ValueError("pipeline: parameters 'bag' and 'output' are required "
                             "(--ros-args -p bag:=DRIVE -p output:=OUT)")
        return build_suite(context, **kw)

    return run_nodes(build, prog="pipeline", argv=argv)
