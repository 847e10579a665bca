"""Issue 14: no command destroys its input; outputs are atomic; resource faults (disk full,
read-only directory, odd paths) end in one line and leave nothing behind."""
from __future__ import annotations

import errno
import hashlib
import os
import shutil
from pathlib import Path

import pytest

from roadcalc_ros.cli import main

REPO = Path(__file__).resolve().parents[1]


def tree_digest(path: Path) -> dict:
    """Every file under ``path`` (or the file itself) -> sha256 of its bytes."""
    path = Path(path)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {str(p.relative_to(path.parent)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in files}


@pytest.fixture
def inputs(tmp_path, synthetic_bag):
    """A small drive bag, a vehicle YAML and a bag folder (study), all copies in tmp_path."""
    bag = tmp_path / "in" / "drive"
    shutil.copytree(synthetic_bag, bag)
    veh = tmp_path / "in" / "car.yaml"
    veh.write_text("base: ref\nname: car\n")
    csv = tmp_path / "in" / "drive.csv"
    csv.write_text("time,fl_fz\n0.0,1.0\n0.001,2.0\n")
    imap = tmp_path / "in" / "map.yaml"
    imap.write_text("wheels:\n  fl:\n    Fz: fl_fz\n")
    return {"bag": bag, "vehicle": veh, "folder": tmp_path / "in", "csv": csv, "map": imap}


#: command line of each command that writes; {IN} is its protected input, {OUT} the output
COMMANDS = {
    "invert": ["invert", "{IN}", "-o", "{OUT}"],
    "simulate": ["simulate", "{IN}", "-o", "{OUT}", "--vehicle", "ref"],
    "run": ["run", "{IN}", "-o", "{OUT}", "--no-check"],
    "replay": ["replay", "{IN}", "-o", "{OUT}"],
    "measure": ["measure", "--vehicle", "{IN}", "-o", "{OUT}", "--duration", "0.1"],
    "invert-vehicle": ["invert", "{BAG}", "--vehicle", "{IN}", "-o", "{OUT}"],
    "study": ["study", "--bags", "{IN}", "-o", "{OUT}"],
    "repair": ["repair", "{IN}", "-o", "{OUT}"],
    "import": ["import", "{IN}", "-o", "{OUT}", "--map", "{MAP}"],
    "import-map": ["import", "{CSV}", "-o", "{OUT}", "--map", "{IN}"],
    "export": ["export", "{IN}", "-o", "{OUT}"],
    "fit-surrogate": ["fit-surrogate", "--tire", "{IN}", "-o", "{OUT}"],
}
INPUT_OF = {"measure": "vehicle", "invert-vehicle": "vehicle", "study": "folder", "import": "csv",
            "import-map": "map", "fit-surrogate": "vehicle"}


def _relations(inp: Path, tmp: Path):
    """Output paths that are, lie inside or contain ``inp`` (directly, via .. and symlinks)."""
    link = tmp / "link_to_input"
    if not link.is_symlink():
        link.symlink_to(inp)
    return {
        "equal": inp,
        "dotdot": inp.parent / "x" / ".." / inp.name,
        "symlink": link,
        "inside": (inp / "sub") if inp.is_dir() else (inp.parent / inp.name / "sub"),
        "containing": inp.parent,
    }


@pytest.mark.parametrize("overwrite", [False, True])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_no_command_overwrites_or_deletes_its_input(command, overwrite, inputs, tmp_path, capsys):
    inp = inputs[INPUT_OF.get(command, "bag")]
    before = tree_digest(inputs["folder"])
    (tmp_path / "x").mkdir(exist_ok=True)
    for relation, out in _relations(inp, tmp_path).items():
        if relation == "inside" and not inp.is_dir():
            continue
        argv = [a.format(IN=inp, OUT=out, BAG=inputs["bag"], MAP=inputs["map"], CSV=inputs["csv"])
                for a in COMMANDS[command]]
        if overwrite:
            argv.append("--overwrite")
        status = main(argv)
        err = capsys.readouterr().err
        assert status == 2, (command, relation, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, (command, relation, err)
        assert "input" in lines[0], (command, relation, err)
        assert tree_digest(inputs["folder"]) == before, (command, relation)


@pytest.mark.parametrize("command", ["invert", "simulate", "measure", "study", "run"])
def test_overwrite_replaces_only_what_roadcalc_writes(command, inputs, tmp_path, capsys):
    """--overwrite on a directory of someone's files (thesis.tex, results.csv): refused, kept."""
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "thesis.tex").write_text("\\documentclass{article}\n")
    (out / "results.csv").write_text("a,b\n1,2\n")
    before = tree_digest(out)
    inp = inputs[INPUT_OF.get(command, "bag")]
    argv = [a.format(IN=inp, OUT=out, BAG=inputs["bag"]) for a in COMMANDS[command]] + ["--overwrite"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "not replaced" in err and len(err.strip().splitlines()) == 1, err
    assert tree_digest(out) == before


def test_check_output_unit(tmp_path):
    from roadcalc_ros.io.outputs import OutputError, check_output, replaceable

    bag = tmp_path / "b"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("x")
    (bag / "b.mcap").write_bytes(b"x")
    assert replaceable(bag)
    (bag / "notes.txt").write_text("mine")
    assert not replaceable(bag)
    f = tmp_path / "file.txt"
    f.write_text("x")
    assert replaceable(f)
    assert check_output(f, [bag], overwrite=True) == f
    with pytest.raises(OutputError, match="output exists"):
        check_output(f, [bag], overwrite=False)
    with pytest.raises(OutputError, match="contains the input"):
        check_output(tmp_path, [bag], overwrite=True)
    # a sibling sharing a name prefix is neither inside nor containing
    assert check_output(tmp_path / "b2", [bag]) == tmp_path / "b2"


# -- resource faults ----------------------------------------------------------------------

@pytest.fixture(scope="module")
def small_drive(tmp_path_factory, ref_bag):
    """0.4 s of the reference drive's loads (no truth: --speed 50)."""
    from roadcalc_ros.io.bags import BagWriter, read_drive

    d = read_drive(ref_bag)
    out = tmp_path_factory.mktemp("small") / "drive"
    with BagWriter(out) as wr:
        wr.write_wrenches(d.t[:400], d.wrench_array()[:, :400])
    return out


@pytest.mark.parametrize("fault", ["ENOSPC while finalising", "EROFS creating the temporary"])
def test_disk_full_and_read_only_directory_fail_cleanly(fault, small_drive, tmp_path, capsys,
                                                        monkeypatch):
    """Tests run as root (a chmod'ed directory stays writable), so both faults are injected
    where the suite meets the file system."""
    import tempfile

    from roadcalc_ros.io import bags

    if fault.startswith("ENOSPC"):
        def close_chunk(self):
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "out"))
        monkeypatch.setattr(bags._CrcMcapWriter, "close_chunk", close_chunk)
    else:
        def mkdtemp(*a, **k):
            raise OSError(errno.EROFS, "Read-only file system", str(tmp_path))
        monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp)
    out = tmp_path / "out"
    assert main(["invert", str(small_drive), "-o", str(out), "--speed", "50"]) == 1
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert ("No space left" if fault.startswith("ENOSPC") else "Read-only") in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []      # nothing left behind


def test_paths_with_spaces_and_non_ascii_characters(small_drive, tmp_path, capsys):
    root = tmp_path / "Messfahrt Süd 2026" / "Prüfstand Ä"
    bag = root / "drive ß 1"
    shutil.copytree(small_drive, bag.parent / small_drive.name)
    (bag.parent / small_drive.name).rename(bag)
    out = root / "Profile ö x"
    assert main(["invert", str(bag), "-o", str(out), "--speed", "50"]) == 0
    assert main(["simulate", str(out), "-o", str(root / "sim é"), "--vehicle", "var1"]) == 0
    assert main(["compare", str(bag), str(root / "sim é")]) == 0
    assert main(["repair", str(out), "-o", str(root / "repariert ü")]) == 0
    capsys.readouterr()
    from roadcalc_ros.io.bags import read_drive
    assert read_drive(root / "repariert ü").n == 400


@pytest.mark.dds
def test_two_runs_at_once_on_one_domain_do_not_mix(small_drive, tmp_path):
    import subprocess
    import sys

    import numpy as np

    from roadcalc_ros.io.bags import BagWriter, read_drive

    d = read_drive(small_drive)
    other = tmp_path / "other"
    with BagWriter(other) as wr:
        wr.write_wrenches(d.t, d.wrench_array() * 1.01)       # a different drive, same times
    procs = {}
    for name, bag in (("a", small_drive), ("b", other)):
        procs[name] = subprocess.Popen(
            [sys.executable, "-m", "roadcalc_ros.cli", "run", str(bag), "-o", str(tmp_path / f"out_{name}"),
             "--speed", "50", "--no-check", "--window", "10"], cwd=REPO,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for name, p in procs.items():
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    for name, bag in (("a", small_drive), ("b", other)):
        src, out = read_drive(bag), read_drive(tmp_path / f"out_{name}")
        assert out.partial is None
        for w in src.wrench:
            np.testing.assert_array_equal(out.wrench[w], src.wrench[w])


@pytest.mark.dds
@pytest.mark.processes
def test_a_node_started_twice_under_one_name_refuses(tmp_path):
    """Two processes of one node under one name (``ros2 run`` twice): the later refuses with
    exit 2 and one line naming the node, the first carries on. The second starts at once, inside
    the first's own name-check window: the case where a symmetric check (refuse when a second
    node of the name is seen) let the first refuse and the second take over (nodes/entry.py
    ``_name_clash``: claims ordered by start time)."""
    import signal
    import subprocess
    import time

    from test_processes import LineWatcher, ros2_run_argv

    ns = f"/twice_{os.getpid()}"
    env = dict(os.environ, ROS_LOG_DIR=str(tmp_path / "log"))
    window = 6.0                                   # the first one's name-check window [s]
    first = subprocess.Popen(ros2_run_argv("recorder_node", "-r", f"__ns:={ns}", "-p",
                                           f"output:={tmp_path / 'a'}"),
                             env=dict(env, ROADCALC_NAME_CHECK_S=str(window)),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        log = LineWatcher(first)
        assert log.wait_for("recording 4 streams", 300), log.text()   # logged before its check
        t_first = time.monotonic()
        second = subprocess.run(ros2_run_argv("recorder_node", "-r", f"__ns:={ns}", "-p",
                                              f"output:={tmp_path / 'b'}"),
                                env=dict(env, ROADCALC_NAME_CHECK_S="60"), capture_output=True,
                                text=True, timeout=300)
        assert second.returncode == 2, second.stderr
        errors = [ln for ln in second.stderr.splitlines() if "error" in ln.lower()]
        assert len(errors) == 1 and "Traceback" not in second.stderr, second.stderr
        assert errors[0].startswith("recorder_node: error: a node named "
                                    f"{ns}/recorder_node is already running"), errors[0]
        # past the first one's whole window (it saw the second's later claim): still running
        time.sleep(max(0.0, t_first + window + 3.0 - time.monotonic()))
        assert first.poll() is None, log.text()
    finally:
        first.send_signal(signal.SIGINT)
        first.wait(timeout=60)
    assert first.returncode == 130, log.text()                 # interrupted, not refused
    assert "already running" not in log.text()
    assert not (tmp_path / "b").exists()
