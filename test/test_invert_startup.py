"""Start-up trims of ``roadcalc invert`` (issue 12): they change no result.

- ``roadcalc_ros.lazy_numpy.defer``: numpy.f2py / numpy.testing stay unexecuted through scipy's
  imports, and are the real modules on first use;
- ``kernels._jit`` imports numba without coverage.py unless coverage was imported before;
- ``kernels.on_demand``: no kernel warmed at load, loaded at its first call; the invert output
  of the command (on demand) equals record by record the one of ``io.offline.invert_bag`` with
  every kernel warmed (each in a fresh process).
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / "bags" / "ref_isoC_50kmh_10s"


def _py(code: str, **env) -> str:
    e = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT), **env)
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=e, cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout


def test_lazy_numpy_submodules_run_on_first_use():
    out = _py("""
        import sys
        import numpy
        from roadcalc_ros.lazy_numpy import defer
        print(defer())
        import scipy.linalg, scipy.optimize        # the clone of numpy's namespace
        f2py = sys.modules["numpy.f2py"]
        print(type(f2py).__name__, type(sys.modules["numpy.testing"]).__name__)
        import numpy.testing as nt
        nt.assert_array_equal(numpy.arange(3), [0, 1, 2])    # executes it
        print(type(nt).__name__, nt is numpy.testing, callable(numpy.f2py.run_main))
    """)
    lines = out.split("\n")
    assert lines[0] == "('numpy.f2py', 'numpy.testing')"
    assert lines[1] == "_LazyModule _LazyModule"
    assert lines[2] == "module True True"


def test_numba_without_coverage_unless_imported_before():
    pytest.importorskip("numba")
    if subprocess.run([sys.executable, "-c", "import coverage"]).returncode != 0:
        pytest.skip("coverage.py not installed: nothing to keep out")
    out = _py("""
        import sys
        import roadcalc_ros.core.kernels._jit as j
        j._import_numba()              # as a kernel module that runs through the JIT
        from numba.misc import coverage_support as c
        print("coverage" in sys.modules, c.coverage_available)
    """)
    assert out.split() == ["False", "False"]
    out = _py("""
        import sys
        import coverage
        import roadcalc_ros.core.kernels._jit as j
        j._import_numba()
        from numba.misc import coverage_support as c
        print("coverage" in sys.modules, c.coverage_available)
    """)
    assert out.split() == ["True", "True"]


def test_on_demand_loads_at_first_call():
    pytest.importorskip("numba")
    out = _py("""
        import numpy as np
        from roadcalc_ros.core import kernels
        with kernels.on_demand():
            m = kernels.get("estimate")
        print(sum(len(f.overloads) for f in m.ENTRIES))
        out = np.empty((2, 3))
        m.times_const(np.ones((2, 3)), np.eye(3), out)
        print(len(m.times_const.overloads), out.tolist() == np.ones((2, 3)).tolist())
        print(kernels._on_demand)
    """, ROADCALC_KERNELS="compiled", ROADCALC_AOT="0")    # the JIT's on-demand loading
    assert out.split("\n")[:3] == ["0", "1 True", "0"]


def _records(d: Path):
    from mcap.reader import make_reader
    out = []
    for f in sorted(d.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _, ch, m in make_reader(fh).iter_messages(log_time_order=False):
                out.append((ch.topic, m.log_time, m.publish_time, m.sequence, m.data))
    return out


def test_invert_on_demand_equals_warmed(tmp_path):
    pytest.importorskip("numba")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _py(f"""
        from roadcalc_ros.cli import main
        assert main(["invert", {str(BAG)!r}, "-o", {str(tmp_path / "a" / "o")!r}]) == 0
    """, ROADCALC_KERNELS="compiled")
    _py(f"""
        from roadcalc_ros.io.offline import invert_bag
        from roadcalc_ros.core import kernels
        kernels.load(("system_a", "sample_map", "estimate"))     # every kernel warmed
        invert_bag({str(BAG)!r}, {str(tmp_path / "b" / "o")!r})
    """, ROADCALC_KERNELS="compiled", ROADCALC_AOT="0")   # the JIT (a: the AOT kernels if built)
    ra, rb = _records(tmp_path / "a" / "o"), _records(tmp_path / "b" / "o")
    assert len(ra) == len(rb) > 300000
    assert ra == rb
    assert (tmp_path / "a" / "o" / "metadata.yaml").read_text() == \
        (tmp_path / "b" / "o" / "metadata.yaml").read_text()


def test_invert_opens_its_input_bag_once(tmp_path, monkeypatch):
    """``roadcalc invert`` of the sensor drive (topics, wrenches, sensors, truth: eight opens
    before) parses the input's metadata.yaml once (``io.bags.shared_readers``); the output
    is the bag the command writes without sharing (same records)."""
    from rosbags.rosbag2 import reader as rr

    from roadcalc_ros.cli import main
    from roadcalc_ros.io import bags
    opened = []
    orig = rr.Reader.open

    def counting(self):
        opened.append(Path(self.path).name)
        return orig(self)
    monkeypatch.setattr(rr.Reader, "open", counting)
    assert main(["invert", str(BAG), "-o", str(tmp_path / "shared")]) == 0
    assert opened == [BAG.name]
    assert getattr(bags._SHARED, "readers", None) is None       # closed at the command's end
    opened.clear()
    monkeypatch.setattr(bags, "shared_readers", contextlib.nullcontext)   # every open its own
    assert main(["invert", str(BAG), "-o", str(tmp_path / "own")]) == 0
    assert len(opened) >= 6
    assert _records(tmp_path / "shared") == _records(tmp_path / "own")
    # guided by the sensors, the /truth topics are copied as stored (not decoded): the input's
    # messages byte for byte
    def truth(records):
        return sorted((t, lt, data) for t, lt, _, _, data in records if t.startswith("/truth/"))
    got = truth(_records(tmp_path / "shared"))
    assert len(got) > 200000 and got == truth(_records(BAG))


def test_shared_readers_reopen_a_rewritten_bag_and_close_at_the_end(tmp_path):
    import numpy as np

    from roadcalc_ros.io import bags
    from roadcalc_ros.io.bags import BagWriter, read_drive, shared_readers

    def write(path, value):
        t = np.arange(20) * 1e-3
        W = np.full((4, 20, 6), value)
        with BagWriter(path) as wr:
            wr.write_wrenches(t, W)
    p = tmp_path / "d"
    write(p, 1.0)
    with shared_readers():
        r1 = bags._open_reader(p)
        r2 = bags._open_reader(p)
        assert r1._reader is r2._reader                          # one reader for both
        r1.close()                                               # (kept open for r2)
        assert read_drive(p).wrench_array()[0, 0, 0] == 1.0
        import shutil
        shutil.rmtree(p)
        write(p, 2.0)                                            # rewritten meanwhile
        assert read_drive(p).wrench_array()[0, 0, 0] == 2.0
        with shared_readers():                                   # nested: the same readers
            assert bags._open_reader(p)._reader is bags._open_reader(p)._reader
        readers = list(bags._SHARED.readers.values())
        assert len(readers) == 2
    assert bags._SHARED.readers is None
    assert all(r.storage is None or not r.storage.storages or
               all(s.bio is None or s.bio.closed for s in r.storage.storages)
               for r in readers)
    own = bags._open_reader(p)                                   # outside: its own reader
    assert not isinstance(own, bags._Borrowed)
    own.close()
