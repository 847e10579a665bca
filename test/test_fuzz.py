"""Issue 14: fuzz corpus (hypothesis, derandomised: the same cases on every run).

Targets and classes of input:
- bag readers (`read_drive` through `roadcalc compare`): random truncation, bit flips, runs of
  0xFF (huge record lengths), lying metadata.yaml (counts, types, topics, garbage), bad values and
  stamps written without validation (NaN, Inf, reordered, duplicated, gap, jitter, wrong type,
  a short wheel, valid);
- the window joiner (`nodes.common.JoinedInputs` + `io.stream.Aligner`, the inversion node's
  input side): drives cut into random windows per stream, then reordered, duplicated (final
  windows too), dropped, poisoned with NaN or a wrong wheel, interleaved at random;
- the YAML loaders: vehicle overlays and surrogate files with one mutated key, and garbage text;
- the importers of `roadcalc import` (RPC III, MDF4, CSV): truncation, bit flips, 0xFF runs,
  garbage bytes.

Each case must end in a result or one line naming what and where (exit 2 from the CLI), never a
traceback, within a time bound (SIGALRM) and a memory bound (RLIMIT_AS: the process's address
space + 512 MB per call). The case counts per class are printed at the end (pytest -s) and
checked against the settings."""
from __future__ import annotations

import contextlib
import resource
import shutil
import signal
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from roadcalc_ros import WHEELS
from roadcalc_ros.cli import main
from roadcalc_ros.io.bags import STATE_TYPE, BagWriter

REPO = Path(__file__).resolve().parents[1]
CASES: Counter = Counter()
# derandomised (the same cases every run), no example database, no shrinking (bounded time:
# a failure is reported with the case as generated)
FUZZ = settings(derandomize=True, deadline=None, database=None, print_blob=False,
                suppress_health_check=list(HealthCheck), phases=(Phase.explicit, Phase.generate))


def fuzz(n: int):
    return settings(FUZZ, max_examples=n)


TIME_LIMIT = 30          # s per case
MEM_LIMIT = 512 << 20    # bytes of address space per case, above what the process has


class Timeout(Exception):
    pass


@contextlib.contextmanager
def bounded(seconds=TIME_LIMIT, extra=MEM_LIMIT):
    def alarm(signum, frame):
        raise Timeout(f"case took more than {seconds} s")

    vm = int(next(ln for ln in Path("/proc/self/status").read_text().splitlines()
                  if ln.startswith("VmSize")).split()[1]) * 1024
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    resource.setrlimit(resource.RLIMIT_AS, (vm + extra, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def cli_one_line(capsys, argv, *, where: str):
    """Run the CLI; exit 0 or 2 with exactly one stderr line naming ``where``."""
    with bounded():
        status = main(argv)
    err = capsys.readouterr().err
    assert status in (0, 2), (status, err)
    if status == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert where in lines[0], (where, lines[0])
    return status


# -- bag readers --------------------------------------------------------------------------

N = 60


def write_bag(path, *, t=None, wrench=None, states=True, wheels=WHEELS):
    t = np.arange(N) * 1e-3 if t is None else t
    W = np.tile(np.arange(6.0), (4, len(t), 1)) if wrench is None else wrench
    with BagWriter(path, validate=False) as wr:
        for j, w in enumerate(WHEELS):
            if w not in wheels:
                continue
            wr.append_wrenches(w, t[: W.shape[1]], W[j])
        if states:
            z = np.zeros((4, len(t), 6))
            wr.write_states(t, z, z, z)
    return Path(path)


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp("fuzz") / "good")


def _mcap(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def _copy(src: Path, dst: Path) -> Path:
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    return dst


@fuzz(60)
@given(frac=st.floats(0.0, 1.0, exclude_max=True))
def test_fuzz_bag_truncation(frac, good_bag, tmp_path_factory, capsys):
    bag = _copy(good_bag, tmp_path_factory.getbasetemp() / "trunc")
    f = _mcap(bag)
    data = f.read_bytes()
    f.write_bytes(data[: int(frac * len(data))])
    CASES["bag readers: truncation"] += 1
    cli_one_line(capsys, ["compare", str(bag), str(bag)], where=str(bag))


@fuzz(50)
@given(flips=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 7)),
                      min_size=1, max_size=8))
def test_fuzz_bag_bit_flips(flips, good_bag, tmp_path_factory, capsys):
    bag = _copy(good_bag, tmp_path_factory.getbasetemp() / "flip")
    f = _mcap(bag)
    data = bytearray(f.read_bytes())
    for pos, bit in flips:
        data[int(pos * len(data))] ^= 1 << bit
    f.write_bytes(bytes(data))
    CASES["bag readers: bit flips"] += 1
    cli_one_line(capsys, ["compare", str(bag), str(bag)], where=str(bag))


@fuzz(10)
@given(pos=st.floats(0, 1, exclude_max=True), run=st.integers(1, 16))
def test_fuzz_bag_huge_lengths(pos, run, good_bag, tmp_path_factory, capsys):
    bag = _copy(good_bag, tmp_path_factory.getbasetemp() / "ff")
    f = _mcap(bag)
    data = bytearray(f.read_bytes())
    i = int(pos * len(data))
    data[i:i + run] = b"\xff" * len(data[i:i + run])
    f.write_bytes(bytes(data))
    CASES["bag readers: 0xFF runs (huge record lengths)"] += 1
    cli_one_line(capsys, ["compare", str(bag), str(bag)], where=str(bag))


META_EDITS = st.one_of(
    st.tuples(st.just("count"), st.integers(-5, 10**12)),
    st.tuples(st.just("type"), st.sampled_from(["geometry_msgs/msg/Wrench", "std_msgs/msg/String",
                                                "nope/msg/Nope", "", "roadcalc_ros/msg/SpindleState"])),
    st.tuples(st.just("drop topic"), st.integers(0, 7)),
    st.tuples(st.just("name"), st.sampled_from(["/spindle/xx/wrench", "", "/spindle/fl/wrench"])),
    st.tuples(st.just("garbage"), st.binary(max_size=64)),
    st.tuples(st.just("storage"), st.sampled_from(["sqlite3", "", "mcap", "foo"])),
    st.tuples(st.just("version"), st.sampled_from([0, 1, 99, "9", None])),
)


@fuzz(60)
@given(edit=META_EDITS, which=st.integers(0, 7))
def test_fuzz_lying_metadata(edit, which, good_bag, tmp_path_factory, capsys):
    bag = _copy(good_bag, tmp_path_factory.getbasetemp() / "meta")
    meta_path = bag / "metadata.yaml"
    kind, value = edit
    if kind == "garbage":
        meta_path.write_bytes(value)
    else:
        meta = yaml.safe_load(meta_path.read_text())
        info = meta["rosbag2_bagfile_information"]
        topics = info["topics_with_message_count"]
        t = topics[which % len(topics)]
        if kind == "count":
            t["message_count"] = value
        elif kind == "type":
            t["topic_metadata"]["type"] = value
        elif kind == "drop topic":
            topics.pop(value % len(topics))
        elif kind == "name":
            t["topic_metadata"]["name"] = value
        elif kind == "storage":
            info["storage_identifier"] = value
        else:
            info["version"] = value
        meta_path.write_text(yaml.safe_dump(meta))
    CASES["bag readers: lying metadata.yaml"] += 1
    cli_one_line(capsys, ["compare", str(bag), str(bag)], where=str(bag))


VALUE_CLASSES = ["nan", "inf", "reordered", "duplicated", "gap", "jitter", "wrong type",
                 "short wheel", "valid"]


@fuzz(90)
@given(kind=st.sampled_from(VALUE_CLASSES), k=st.integers(1, N - 2), w=st.integers(0, 3),
       c=st.integers(0, 5))
def test_fuzz_bad_values_and_stamps(kind, k, w, c, tmp_path_factory, capsys):
    d = tmp_path_factory.getbasetemp() / "vals"
    if d.exists():
        shutil.rmtree(d)
    t = np.arange(N) * 1e-3
    W = np.tile(np.arange(1.0, 7.0), (4, N, 1))
    kw = {}
    if kind == "nan":
        W[w, k, c] = np.nan
    elif kind == "inf":
        W[w, k, c] = -np.inf
    elif kind == "reordered":
        t[[k, k + 1]] = t[[k + 1, k]]
    elif kind == "duplicated":
        t[k] = t[k - 1]
    elif kind == "gap":
        t[k:] += 0.05
    elif kind == "jitter":
        t[k] += 3e-4
    elif kind == "short wheel":
        kw["wheels"] = tuple(x for x in WHEELS if x != WHEELS[w])
    if kind == "wrong type":             # one wheel's wrench topic holds SpindleState messages
        bag = d
        with BagWriter(bag, validate=False) as wr:
            for j, x in enumerate(WHEELS):
                if j == w:
                    wr.write_samples(f"/spindle/{x}/wrench", STATE_TYPE, t, {"wheel": x})
                else:
                    wr.append_wrenches(x, t, W[j])
    else:
        bag = write_bag(d, t=t, wrench=W, states=kind != "short wheel", **kw)
    CASES[f"bag readers: values and stamps: {kind}"] += 1
    status = cli_one_line(capsys, ["compare", str(bag), str(bag)], where=str(bag))
    # "reordered": samples stored out of order with their stamps are read back in stamp order
    # (valid); every other class is refused
    assert status == {"valid": 0}.get(kind, 2) or kind == "reordered", (kind, status)


# -- window joiner ------------------------------------------------------------------------

@st.composite
def window_plans(draw):
    """A list of (stream, first, n, final, drive, poison) deliveries for two streams."""
    drives = draw(st.lists(st.integers(3, 40), min_size=1, max_size=3))
    per_stream = {}
    for name in ("wrench", "state"):
        out = []
        for dnum, length in enumerate(drives):
            first = 0
            while first < length:
                n = draw(st.integers(1, 12))
                n = min(n, length - first)
                out.append([name, first, n, first + n == length, dnum, None])
                first += n
        per_stream[name] = out
    for name, seq in per_stream.items():
        for _ in range(draw(st.integers(0, 3))):
            if not seq:
                break
            op = draw(st.sampled_from(["swap", "dup", "drop", "nan", "wheel", "dup final"]))
            i = draw(st.integers(0, len(seq) - 1))
            # reordering within a drive; a drive's first and final windows are not moved:
            # without a drive id in the window message, a window of drive k arriving after drive
            # k's final window cannot be told from the start of drive k + 1 (one DDS writer never
            # reorders)
            if op == "swap" and i + 1 < len(seq) and seq[i][1] and seq[i + 1][1] \
                    and not seq[i][3] and not seq[i + 1][3]:
                seq[i], seq[i + 1] = seq[i + 1], seq[i]
            elif op == "dup":
                seq.insert(i + 1, list(seq[i]))
            elif op == "dup final":
                finals = [j for j, s in enumerate(seq) if s[3]]
                j = finals[i % len(finals)]
                seq.insert(j + 1, list(seq[j]))   # repeated at once (a re-sent final window)
            elif op == "drop" and not seq[i][3]:
                # lost windows (never a final one: a stream that loses a whole drive would
                # count drives differently from the others, again for want of a drive id)
                seq.pop(i)
            elif op in ("nan", "wheel") and not seq[i][3]:   # a rejected final = a lost one
                seq[i][5] = op
    # interleave the two streams at random, keeping each stream's own order
    a, b = per_stream["wrench"], per_stream["state"]
    order = draw(st.permutations([0] * len(a) + [1] * len(b)))
    ia = ib = 0
    plan = []
    for o in order:
        if o == 0:
            plan.append(a[ia])
            ia += 1
        else:
            plan.append(b[ib])
            ib += 1
    return plan


def _msg(name, first, n, final, drive, poison):
    from roadcalc_ros.msg import SpindleStateWindow, WrenchWindow
    from roadcalc_ros.nodes.common import fill_window_msg

    rows = np.zeros((n, 6))
    rows[:, 0] = drive
    rows[:, 1] = np.arange(first, first + n)
    if poison == "nan":
        rows[n // 2, 3] = np.nan
    wheel = "fr" if poison == "wheel" else "fl"
    kw = dict(wheel=wheel, first_sample=first, sample_period=1e-3, final=final, t0=first * 1e-3)
    if name == "wrench":
        return fill_window_msg(WrenchWindow(), wrench=rows, **kw)
    return fill_window_msg(SpindleStateWindow(), position=rows, velocity=rows, acceleration=rows, **kw)


@fuzz(150)
@given(plan=window_plans())
def test_fuzz_window_joiner(plan):
    """Whatever arrives, every joined block pairs the same samples of the same drive, in order."""
    from roadcalc_ros.nodes.common import JoinedInputs

    problems = []
    inputs = JoinedInputs({"wrench": "spindle/fl/wrench_window", "state": "spindle/fl/state_window"},
                          {"wrench": "fl", "state": "fl"}, report=problems.append,
                          on_gap=lambda: inputs.aligner.reset(), what="the inversion")
    CASES["window joiner"] += 1
    with bounded():
        for item in plan:
            inputs.receive(item[0], _msg(*item))
            while True:                  # what the nodes' _process does
                while (got := inputs.aligner.pop()) is not None:
                    first, data = got
                    wr, stt = data["wrench"]["wrench"], data["state"]["position"]
                    m = wr.shape[0]
                    ok = (stt.shape[0] == m and np.array_equal(wr[:, :2], stt[:, :2])  # drive, sample
                          and np.array_equal(wr[:, 1], np.arange(first, first + m))
                          and np.unique(wr[:, 0]).size == 1)                    # one drive per block
                    assert ok, repr((plan, first, wr[:, :2].tolist(), stt[:, :2].tolist()))
                if inputs.aligner.final:
                    inputs.aligner.reset()     # the drive ended; held windows start the next
                    continue
                break
    assert all("\n" not in p for p in problems)


# -- YAML loaders -------------------------------------------------------------------------

def _leaves(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, prefix + (k,))
        else:
            yield prefix + (k,)


def _mutated_yaml(src, path, which, value, garbage, text):
    """``src`` with its leaf number ``which`` (modulo the leaves) set to ``value``, or ``text``
    itself when ``garbage``, written to ``path``."""
    if garbage:
        path.write_text(text)
        return path
    doc = yaml.safe_load(Path(src).read_text())
    leaves = list(_leaves(doc))
    key = leaves[which % len(leaves)]
    d = doc
    for k in key[:-1]:
        d = d[k]
    d[key[-1]] = value
    path.write_text(yaml.safe_dump(doc))
    return path


BAD_VALUES = st.one_of(st.sampled_from([-1.0, 0.0, -1e300, 1e308, "abc", True, None, [], [1.0],
                                        {"a": 1}, ".nan", "-.inf"]),
                       st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))


@fuzz(80)
@given(which=st.integers(0, 10**6), value=BAD_VALUES, garbage=st.booleans(),
       text=st.text(max_size=80))
def test_fuzz_vehicle_yaml(which, value, garbage, text, tmp_path_factory):
    from roadcalc_ros.io.config import ConfigError, load_vehicle

    path = _mutated_yaml(REPO / "config" / "vehicles" / "ref.yaml",
                         tmp_path_factory.getbasetemp() / "car.yaml", which, value, garbage, text)
    CASES["YAML loaders: vehicle"] += 1
    with bounded():
        try:
            load_vehicle(str(path))
        except ConfigError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc), str(exc)


@fuzz(80)
@given(which=st.integers(0, 10**6), value=BAD_VALUES, garbage=st.booleans(),
       text=st.text(max_size=80))
def test_fuzz_surrogate_yaml(which, value, garbage, text, tmp_path_factory):
    from roadcalc_ros.io.config import ConfigError
    from roadcalc_ros.io.inputs import load_two_step_config

    path = _mutated_yaml(REPO / "config" / "surrogate.yaml",
                         tmp_path_factory.getbasetemp() / "sur.yaml", which, value, garbage, text)
    CASES["YAML loaders: surrogate"] += 1
    with bounded():
        try:
            load_two_step_config("ref", str(path))
        except ConfigError as exc:
            assert str(path) in str(exc) and "\n" not in str(exc), str(exc)


# -- importers (issue 10: roadcalc import of RPC III, MDF4, CSV) ---------------------------

@pytest.fixture(scope="module")
def lab_files(tmp_path_factory):
    """A valid lab file of each format and its channel map (test_exchange.Lab)."""
    from test_exchange import Lab

    d = tmp_path_factory.mktemp("lab")
    lab = Lab(n=600)
    files = {}
    for fmt in ("rsp", "mf4", "csv"):
        files[fmt] = d / f"drive.{fmt}"
        lab.write(files[fmt], fmt)
    return files, lab.map(d / "map.yaml")


IMPORT_DAMAGE = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0, 1, exclude_max=True)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.floats(0, 1, exclude_max=True),
                                                  st.integers(0, 7)), min_size=1, max_size=6)),
    st.tuples(st.just("ff"), st.floats(0, 1, exclude_max=True)),
    st.tuples(st.just("garbage"), st.binary(max_size=200)),
)


def _damage(data: bytes, how) -> bytes:
    kind, arg = how
    if kind == "truncate":
        return data[: int(arg * len(data))]
    if kind == "garbage":
        return arg
    b = bytearray(data)
    if kind == "ff":
        i = int(arg * len(b))
        b[i:i + 8] = b"\xff" * len(b[i:i + 8])
    else:
        for pos, bit in arg:
            b[int(pos * len(b))] ^= 1 << bit
    return bytes(b)


@pytest.mark.parametrize("fmt", ["rsp", "mf4", "csv"])
def test_fuzz_importers(fmt, lab_files, tmp_path_factory, capsys):
    files, imap = lab_files
    data = files[fmt].read_bytes()

    @fuzz(25)
    @given(how=IMPORT_DAMAGE)
    def case(how):
        d = tmp_path_factory.getbasetemp() / f"imp_{fmt}"
        if d.exists():
            shutil.rmtree(d)
        d.mkdir()
        src = d / files[fmt].name
        src.write_bytes(_damage(data, how))
        CASES[f"importers: {dict(rsp='RPC III', mf4='MDF4', csv='CSV')[fmt]}"] += 1
        cli_one_line(capsys, ["import", str(src), "-o", str(d / "bag"), "--map", str(imap)],
                     where=str(src))

    case()


def test_zz_fuzz_case_counts(capsys):
    """The corpus ran (counts per class; printed with pytest -s)."""
    if not CASES:
        pytest.fail("run the whole module: the fuzz tests above fill the counts")
    with capsys.disabled():
        print("\nfuzz corpus, cases per class:")
        for k, v in sorted(CASES.items()):
            print(f"  {k}: {v}")
        print(f"  total: {sum(CASES.values())}")
    assert CASES["window joiner"] >= 150 and CASES["YAML loaders: vehicle"] >= 80
