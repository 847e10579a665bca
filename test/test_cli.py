"""The `roadcalc` command: subcommands, exit status 0/2, one clear line for a user's mistake."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def roadcalc(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def one_error_line(proc, *needles):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def test_compare_identical_drives_is_perfect_json(synthetic_bag):
    p = roadcalc("compare", synthetic_bag, synthetic_bag, "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert set(res) == {"fl", "fr", "rl", "rr"}
    for wheel in res.values():
        for ch in ("Fx", "Fy", "Fz", "Mx", "My", "Mz"):
            m = wheel[ch]
            assert m["rms_error"] == 0.0 and m["correlation"] == pytest.approx(1.0)
            assert m["damage_ratio"] == pytest.approx(1.0) and m["lag"] == 0.0


def test_compare_table(synthetic_bag):
    p = roadcalc("compare", synthetic_bag, synthetic_bag)
    assert p.returncode == 0 and "Fz" in p.stdout and "fl" in p.stdout


def test_bad_input_exit_2(synthetic_bag, tmp_path):
    one_error_line(roadcalc("compare", synthetic_bag, tmp_path / "nope"), "nope", "does not exist")
    (tmp_path / "empty").mkdir()
    one_error_line(roadcalc("compare", tmp_path / "empty", synthetic_bag), "empty", "metadata")
    one_error_line(roadcalc("replay", synthetic_bag, "-o", synthetic_bag), "is the input")
    assert roadcalc("frobnicate").returncode == 2  # argparse: unknown subcommand


def test_replay_round_trip_command(synthetic_bag, tmp_path):
    out = tmp_path / "rep"
    p = roadcalc("replay", synthetic_bag, "-o", out, "--window", 100)
    assert p.returncode == 0, p.stderr
    assert "replayed 2000 samples x 4 wheels" in p.stdout and "x real time" in p.stdout
    p = roadcalc("compare", synthetic_bag, out, "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert all(res[w][c]["rms_error"] == 0.0 for w in res for c in res[w])
