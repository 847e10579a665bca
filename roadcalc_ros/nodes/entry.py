"""Entry points of the executables (``ros2 run roadcalc_ros <exe>``) and the in-process runner.

Each executable builds its node(s) from ``--ros-args`` parameters, spins until every node's
``done`` future is set (replay: final window sent; recorder: bag finalised), and exits 0, or 1
when a node reports a failure, or 2 with one line on stderr for bad parameters or input.
SIGINT/SIGTERM stop the spin loop (:class:`StopSignals`); recorders finalise their bags on the way out.
"""
from __future__ import annotations

import math
import os
import signal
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

from roadcalc_ros.nodes.common import check_max_ahead

USER_ERRORS = (ValueError, OSError, ParameterException, InvalidParameterTypeException,
               InvalidParameterValueException, ParameterUninitializedException)


class StopSignals:
    """SIGINT/SIGTERM as a flag for the spin loop (installed for the duration of a run).

    rclpy installs its own handlers only for the default context; with a private context SIGINT
    would raise KeyboardInterrupt anywhere (inside rclpy's C++ calls too: a pybind11 traceback)
    and SIGTERM would kill the process before the recorder finalises. These handlers only record
    the signal: the loop stops, the nodes are closed (the recorder finalises and marks the bag
    partial) and the exit status is 128 + signal (130, 143). They never raise, since an exception
    raised in a handler that runs inside a weakref callback or ``__del__`` is swallowed. A second
    signal while finishing exits at once (the recording's temporary is kept for ``repair``).
    """

    def __init__(self, prog: str):
        self.prog = prog
        self.signum: int | None = None
        self._old = {}

    def __enter__(self):
        import threading
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.signum is not None:
            os.write(2, f"{self.prog}: second signal, exiting without finalising\n".encode())
            os._exit(128 + signum)
        self.signum = signum

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False

    @property
    def status(self) -> int | None:
        return None if self.signum is None else 128 + self.signum


def node_failure(nodes) -> str | None:
    """The first failure a node reported (attribute ``failure``: the drive cannot go on)."""
    for n in nodes:
        text = getattr(n, "failure", None)
        if text:
            return f"{n.get_name()}: {text}"
    return None


def run_nodes(build: Callable[..., Sequence], *, prog: str, argv: Sequence[str] | None = None,
              context=None, timeout: float | None = None, fail_fast: bool = False,
              burst: bool | Callable[[], bool] = False) -> int:
    """Create the nodes with ``build(context=...)``, spin them, tidy up; return the exit status.

    0 when every node with a ``done`` future finished well, 1 when one failed (``fail_fast``:
    also as soon as any node sets ``failure`` or a callback raises: the nodes are closed at
    once, a recorder marks its bag partial with the reason), 2 for bad parameters or input,
    130 / 143 after SIGINT / SIGTERM.  ``burst`` (or a callable asked after ``build``): the
    drive is replayed as fast as it goes, which selects the executor (:func:`make_executor`).
    """
    argv = list(sys.argv if argv is None else argv)
    started_ns = time.time_ns()         # this process's claim on its node names (_name_clash)
    own_context = context is None
    if own_context:
        from roadcalc_ros.nodes.dds import use_suite_profile
        use_suite_profile()     # config/fastdds.xml unless the user chose a profile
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
    reason = None
    executor = None
    with StopSignals(prog) as stop:
        try:
            try:
                nodes = list(build(context=context))
                executor = make_executor(context, burst=burst() if callable(burst) else burst)
            except USER_ERRORS as exc:
                print(f"{prog}: error: {exc}", file=sys.stderr)
                return 2
            for n in nodes:
                executor.add_node(n)
            freeze_heap(context)
            if own_context:                   # an executable: one node per name on the domain
                clash = _name_clash(nodes, executor, stop, started_ns)
                if clash:
                    print(f"{prog}: error: {clash}", file=sys.stderr)
                    return 2
            # nodes with a `done` future finish (replay, recorder); the others (vehicle,
            # inversion, batcher) serve one drive after another until shut down
            futures = [n.done for n in nodes if getattr(n, "done", None) is not None]
            t_end = None if timeout is None else time.monotonic() + timeout
            while context.ok() and stop.signum is None and not (futures and all(f.done() for f in futures)):
                try:
                    executor.spin_once(timeout_sec=0.1)
                except (KeyboardInterrupt, ExternalShutdownException):
                    raise
                except Exception as exc:
                    if not fail_fast:
                        raise
                    reason = f"{type(exc).__name__}: {exc}"
                if fail_fast and reason is None:
                    reason = node_failure(nodes)
                if reason is not None:
                    print(f"{prog}: error: a node failed: {reason}", file=sys.stderr)
                    status = 1
                    break
                if t_end is not None and time.monotonic() > t_end:
                    print(f"{prog}: error: not finished after {timeout} s", file=sys.stderr)
                    status = 1
                    break
            if stop.status is not None:
                status = stop.status
            elif not context.ok() and not status:  # shut down from outside
                status = 130
            for f in futures:
                if f.done() and not f.result()[0]:
                    status = status or 1
        except (KeyboardInterrupt, ExternalShutdownException):
            status = stop.status or 130
        finally:
            why = None
            if status in (130, 143):
                why = ("interrupted before the end of the drive (SIG"
                       + ("TERM" if status == 143 else "INT") + ")")
            elif reason is not None:
                why = f"a node failed: {reason}"
            for n in nodes:
                close = getattr(n, "close", None)
                if close is not None:
                    try:
                        close(why)
                    except Exception as exc:  # finalising must not hide the original status
                        print(f"{prog}: error while finalising {n.get_name()}: {exc}", file=sys.stderr)
                        status = status or 1
            if stop.status is not None and status not in (130, 143):
                status = stop.status
            _teardown(executor, nodes, context if own_context else None, prog)
    return status


_frozen_for = [None]     # the context freeze_heap last ran for


def freeze_heap(context) -> None:
    """Issue 12: once the nodes are built, collect the start-up garbage and move everything
    left (modules, the compiled kernels, models, bags read: ~150k objects) into the garbage
    collector's permanent generation (``gc.freeze``), so that a full collection during the
    drive no longer traverses it: one cost 50-170 ms of a 0.5 s burst here, at a random
    moment. Objects are freed by reference counting as before; what was frozen by an earlier
    build is unfrozen first (a test process builds many suites), so nothing piles up.
    Once per context (``build_suite`` and ``run_nodes`` both call it)."""
    import gc

    if _frozen_for[0] is context:
        return
    _frozen_for[0] = context
    gc.unfreeze()
    gc.collect()
    gc.freeze()


#: values of ROADCALC_EXECUTOR: ``auto`` (the default: rclpy's EventsExecutor), ``events`` (the
#: same) or ``default`` (its SingleThreadedExecutor)
EXECUTORS = ("auto", "events", "default")


def make_executor(context, burst: bool = False):
    """The executor of a run: rclpy's (experimental, C++) EventsExecutor or its
    SingleThreadedExecutor, chosen by ``ROADCALC_EXECUTOR=auto|events|default``; ``auto`` (the
    default) is the EventsExecutor, for bursts and paced runs, in one process and in the node
    executables alike (``burst`` no longer changes the choice; kept for the callers).

    Issue 12: the SingleThreadedExecutor rebuilds its wait set in Python on every spin (all
    subscriptions, timers and guard conditions of all nodes), ~200-270 us per message taken
    in the suite against 7-30 us with the EventsExecutor (``benchmarks/bench_rclpy_floor.py``):
    about half the CPU of every process of the suite (``bench_suite.py``).  Paced at rate 1 in
    one process it had seemed to fall behind (p50 latency 0.9 s against 48 ms at window 10):
    the latency counts from a window's arrival at the inversion, and the SingleThreadedExecutor
    serves the replay's timer only after every ready subscription, so its backlog stayed in
    the replay (windows published up to 0.7-1.7 s late at window 10: ``replay lag`` in
    ``bench_suite.py``; at window 1 both take 23-26 s for a 2 s drive) while the EventsExecutor,
    first come first served, publishes on time and shows the same backlog in the consumers'
    latency. With the CPU to keep up it is the faster of the two.  Node and suite tests pass
    with both."""
    which = os.environ.get("ROADCALC_EXECUTOR", "").strip().lower() or "auto"
    if which not in EXECUTORS:
        raise ValueError(f"environment variable ROADCALC_EXECUTOR: {which!r}, expected one of "
                         f"{', '.join(EXECUTORS)}")
    if which in ("events", "auto"):
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:          # an rclpy without it: the classic executor
            return SingleThreadedExecutor(context=context)
        return _events_executor(EventsExecutor, context)
    return SingleThreadedExecutor(context=context)


def _events_executor(factory, context):
    """rclpy's EventsExecutor calls ``faulthandler.enable()``, which needs a ``sys.stderr`` with
    a file descriptor: when it has none (the command called in-process with its output
    captured, e.g. pytest's capsys), it is built with the process's own stderr in its place;
    with none at all the SingleThreadedExecutor runs."""
    try:
        sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):    # io.UnsupportedOperation is an OSError
        real = sys.__stderr__
        try:
            real.fileno()
        except (AttributeError, OSError, ValueError):
            return SingleThreadedExecutor(context=context)
        captured, sys.stderr = sys.stderr, real
        try:
            return factory(context=context)
        finally:
            sys.stderr = captured
    return factory(context=context)


#: how long an executable looks for another node of its name before it starts [s]
NAME_CHECK_S = float(os.environ.get("ROADCALC_NAME_CHECK_S", "3.0"))
#: hidden topic prefix of the name claims (one publisher per executable node, see _name_clash)
CLAIM_PREFIX = "/_roadcalc_name_claims"
#: how long a node of the same name without a claim must stay before it counts [s]
FOREIGN_GRACE_S = 3.0


def _claim_key(token: str) -> tuple:
    """Order of two claims: start time [ns], then pid and a random part (never equal)."""
    stamp, pid, rand = token[1:].split("_")
    return int(stamp), int(pid), rand


def _name_clash(nodes, executor, stop, started_ns: int | None = None) -> str | None:
    """Another node of the same fully qualified name on this domain, started *earlier* (found
    by discovery within NAME_CHECK_S): this one refuses, since two would share topics,
    parameters and logs; the earlier one carries on.

    Looking only for a second node of the name would be symmetric: a node started while the
    first one is still looking is seen by the first, which then refuses, and the second - started
    before the first went - finds nobody once it looks and takes over (the cause of the
    name-clash test that failed under pytest: it started the second process as soon as the first
    logged its start, inside the first's window). So each node claims its name with a publisher
    on the hidden topic ``/_roadcalc_name_claims/<ns>/<name>/t<start ns>_<pid>_<random>`` and
    refuses only for an earlier claim (every node orders the claims alike: exactly one of two
    started at once carries on). A node of the name without a claim (not a roadcalc executable)
    counts as earlier once it has been there for FOREIGN_GRACE_S (a node that is going away
    loses its claim and its graph entry one after the other).
    """
    import secrets

    from std_msgs.msg import Empty

    started_ns = time.time_ns() if started_ns is None else started_ns
    token = f"t{started_ns}_{os.getpid()}_{secrets.token_hex(4)}"
    mine = _claim_key(token)
    prefixes = {}
    for n in nodes:
        fqn = n.get_fully_qualified_name()
        prefixes[n] = f"{CLAIM_PREFIX}{fqn}/"
        n.create_publisher(Empty, f"{CLAIM_PREFIX}{fqn}/{token}", 1)
    t_end = time.monotonic() + NAME_CHECK_S
    foreign_since = {}
    while stop.signum is None:
        now = time.monotonic()
        if now >= t_end and not foreign_since:      # (a claimless node: wait out its grace)
            return None
        executor.spin_once(timeout_sec=0.05)
        topics = None
        for n in nodes:
            seen = sum(1 for name, ns in n.get_node_names_and_namespaces()
                       if name == n.get_name() and ns == n.get_namespace())
            if topics is None:
                topics = [t for t, _ in n.get_topic_names_and_types()
                          if t.startswith(CLAIM_PREFIX + "/")]
            pre = prefixes[n]
            claims = [t[len(pre):] for t in topics if t.startswith(pre) and "/" not in t[len(pre):]]
            others = []
            for c in claims:
                try:
                    if c != token:
                        others.append(_claim_key(c))
                except ValueError:
                    others.append(None)                     # malformed: not ours to order
            earlier = any(k is None or k < mine for k in others)
            if seen > len(others) + 1:                      # a node of the name without a claim
                foreign_since.setdefault(n, now)
            else:
                foreign_since.pop(n, None)
            if earlier or now - foreign_since.get(n, now) >= FOREIGN_GRACE_S:
                domain = os.environ.get("ROS_DOMAIN_ID", "0")
                return (f"a node named {n.get_fully_qualified_name()} is already running on "
                        f"ROS_DOMAIN_ID {domain}; give this one another name (--ros-args -r "
                        f"__node:=NAME) or namespace (-r __ns:=/NS)")
    return None


def _teardown(executor, nodes, context, prog, limit: float = 20.0) -> None:
    """Executor, nodes and (own) context down; a watchdog ends the process if rclpy hangs here
    (the outputs are final by now)."""
    import threading

    done = threading.Event()

    def watchdog():
        if not done.wait(limit):
            os.write(2, f"{prog}: rclpy teardown hung for {limit:g} s; exiting\n".encode())
            os._exit(1)

    threading.Thread(target=watchdog, daemon=True).start()
    try:
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        for n in nodes:
            try:
                n.destroy_node()
            except Exception:
                pass
        if context is not None:
            rclpy.try_shutdown(context=context)
    finally:
        done.set()


def exit_hard(status: int) -> None:
    """Flush and leave without the interpreter's teardown (rclpy/pybind11 objects destroyed at
    exit can raise after an interrupt); used by the executables (``roadcalc_ros.cli.exit_hard``)."""
    from roadcalc_ros.cli import exit_hard as leave
    leave(status)


def _main(fn):
    def wrapped(argv=None) -> int:
        status = fn(argv)
        if argv is None:            # an executable: leave without interpreter teardown
            exit_hard(status)
        return status
    wrapped.__name__ = fn.__name__
    wrapped.__doc__ = fn.__doc__
    return wrapped


@_main
def replay_node(argv=None) -> int:
    from roadcalc_ros.nodes.replay import ReplayNode
    return run_nodes(lambda context: [ReplayNode(context=context)], prog="replay_node", argv=argv)


@_main
def recorder_node(argv=None) -> int:
    from roadcalc_ros.nodes.recorder import RecorderNode
    return run_nodes(lambda context: [RecorderNode(context=context)], prog="recorder_node", argv=argv)


@_main
def vehicle_node(argv=None) -> int:
    from roadcalc_ros.nodes.vehicle import VehicleNode
    return run_nodes(lambda context: [VehicleNode(context=context)], prog="vehicle_node", argv=argv)


@_main
def inversion_node(argv=None) -> int:
    from roadcalc_ros.nodes.inversion import InversionNode

    def build(context):
        nd = InversionNode(context=context)
        # issue 12: the inverter for DESIGN.md's default 1000 Hz prepared while the node waits
        # (build_suite knows the drive's period; a process of its own does not): the first
        # window of a live drive no longer builds it (10-30 ms; another period builds its own)
        nd.prepare(1e-3)
        return [nd]
    return run_nodes(build, prog="inversion_node", argv=argv)


@_main
def batcher_node(argv=None) -> int:
    from roadcalc_ros.nodes.batcher import BatcherNode
    return run_nodes(lambda context: [BatcherNode(context=context)], prog="batcher_node", argv=argv)


#: per vehicle guide: the sensor topics slower than the wrench that its guidance interpolates
#: (an inversion node's ``latency_sensors``; the 1 kHz joint states never arrive after the
#: wrench window of their samples)
LATENCY_SENSORS = {"auto": "chassis/odom,chassis/imu", "ins": "chassis/odom,chassis/imu",
                   "imu": "chassis/imu", "wheels": "", "truth": ""}


def build_suite(context, *, bag: str, output: str, namespace: str = "", window: int = 50,
                rate: float = 0.0, vehicle: str = "ref", surrogate: str = "",
                reference_bag: str | None = None, overwrite: bool = False,
                start_offset: float = 0.0, duration: float = 0.0, guide: str = "auto",
                max_ahead: int | None = None, target_speed: float = 0.0) -> list:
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

    from roadcalc_ros.io.outputs import check_output

    check_output(output, [bag, reference_bag], overwrite=overwrite, option="output")
    if max_ahead is None:
        from roadcalc_ros.core.method.estimate import estimator_config
        from roadcalc_ros.io.bags import read_drive
        from roadcalc_ros.io.sensors import sensor_topics_in
        from roadcalc_ros.io.truth import bag_topics
        max_ahead = 2000
        if sensor_topics_in(bag_topics(bag)) and guide != "truth":
            h = read_drive(bag).sample_period
            c = estimator_config()
            lag = int(math.ceil(max(c["start_window"], c["start_fit"]) / h)) + 2 * int(window)
            max_ahead = max(max_ahead, lag + 100)
    else:                 # a user's credit below the start lag would stall the run: refused
        from roadcalc_ros.io.bags import read_drive
        from roadcalc_ros.io.guidance import choose_setup
        from roadcalc_ros.io.truth import bag_topics
        ref = bag if reference_bag is None else reference_bag
        setup = choose_setup(str(guide), bag_topics(ref), ref)
        check_max_ahead(int(max_ahead), setup, read_drive(bag).sample_period, "max_ahead")
    kw = dict(context=context, namespace=namespace)
    common = [P("vehicle", value=vehicle), P("surrogate", value=surrogate)]
    nodes = [RecorderNode(**kw, parameter_overrides=[
        P("output", value=str(output)), P("overwrite", value=overwrite),
        P("topics", value=default_topics(("wrench", "state", "profile")))])]
    nodes.append(VehicleNode(**kw, parameter_overrides=common + [
        P("reference_bag", value=str(bag if reference_bag is None else reference_bag)),
        P("guide", value=str(guide)), P("target_speed", value=float(target_speed))]))
    # live, sensor guidance: the 'ready' latency counts the slower guidance sensors too
    lat = [P("latency_sensors", value=LATENCY_SENSORS.get(str(guide), ""))] if rate > 0 else []
    nodes += [InversionNode(**kw, wheel=w, parameter_overrides=common + lat)
              for w in ("fl", "fr", "rl", "rr")]
    nodes.append(ReplayNode(**kw, parameter_overrides=[
        P("bag", value=str(bag)), P("window", value=int(window)), P("rate", value=float(rate)),
        P("start_offset", value=float(start_offset)), P("duration", value=float(duration)),
        P("pace", value=len(nodes)), P("wait_for_subscribers", value=1),
        P("max_ahead", value=int(max_ahead)), P("sensors", value=guide != "truth")]))
    for nd in nodes[2:6]:       # issue 12: the inverters' set-up before the drive starts
        nd.prepare(nodes[-1].dt)
    freeze_heap(context)
    return nodes


@_main
def pipeline(argv=None) -> int:
    """``pipeline``: the composed suite; parameters ``bag``, ``output`` (+ window, rate, vehicle,
    surrogate, overwrite, start_offset, duration, guide, max_ahead: 0 = the default) from
    ``--ros-args -p name:=value``."""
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
                  duration=float(get("duration", 0.0)), guide=str(get("guide", "auto")),
                  max_ahead=(lambda v: None if v is None or int(v) <= 0 else int(v))(
                      get("max_ahead", 0)))
        probe.destroy_node()
        rate[0] = float(kw["rate"])
        if not kw["bag"] or not kw["output"]:
            raise ValueError("pipeline: parameters 'bag' and 'output' are required "
                             "(--ros-args -p bag:=DRIVE -p output:=OUT)")
        return build_suite(context, **kw)

    rate = [1.0]
    return run_nodes(build, prog="pipeline", argv=argv, fail_fast=True,
                     burst=lambda: rate[0] == 0)
