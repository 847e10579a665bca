"""Issue 14: the README's command lines work as written, from any working directory, on the
installed package (`./setup.sh`), and the defaults also resolve after `pip install .`."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from roadcalc_ros import WHEELS

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
VENV_BIN = Path(sys.prefix) / "bin"


def sh_block(after: str) -> str:
    """The first ```sh block after the line containing ``after``."""
    i = README.index(after)
    m = re.search(r"```sh\n(.*?)```", README[i:], re.S)
    assert m, after
    return m.group(1)


def user_env(tmp_path) -> dict:
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    env["ROS_LOG_DIR"] = str(tmp_path / "roslog")
    env.pop("PYTHONPATH", None)          # the installed package, not the source tree
    env.pop("ROADCALC_CONFIG_DIR", None)
    return env


def test_readme_examples_run_as_written_from_a_temporary_directory(tmp_path):
    lines = [ln for ln in sh_block("From any directory").splitlines() if ln.strip()]
    assert len(lines) >= 8 and all(ln.startswith("roadcalc ") for ln in lines)
    assert {ln.split()[1] for ln in lines} >= {"measure", "invert", "simulate", "compare", "run",
                                               "replay", "repair", "study"}
    cwd = tmp_path / "work"
    cwd.mkdir()
    env = user_env(tmp_path)
    for line in lines:
        p = subprocess.run(["bash", "-c", line], cwd=cwd, env=env, capture_output=True, text=True,
                           timeout=900)
        assert p.returncode == 0, (line, p.stdout[-2000:], p.stderr[-3000:])
        assert "Traceback" not in p.stderr, (line, p.stderr)
    for out in ("drive", "profiles", "var1_sim", "run_out", "replayed", "repaired"):
        assert (cwd / out / "metadata.yaml").is_file(), out
    assert (cwd / "study" / "metrics.json").is_file()


@pytest.mark.dds
@pytest.mark.processes
def test_seven_process_recipe_starts_as_written(tmp_path, ref_bag):
    """The README's seven processes, verbatim (in a directory that has the checkout's `.venv`
    and `bags` as the README assumes); their profiles equal the offline inversion."""
    block = sh_block("Seven processes")
    cwd = tmp_path / "checkout"
    cwd.mkdir()
    (cwd / ".venv").symlink_to(Path(sys.prefix))
    (cwd / "bags").symlink_to(REPO / "bags")
    # the recorder's pid right after its line: `wait %1` fails with 127 when the recorder has
    # already finished and bash has dropped the job; `wait $pid` still gives its exit status
    lines = block.splitlines()
    k = next(i for i, ln in enumerate(lines) if "recorder_node" in ln)
    block = "\n".join(lines[:k + 1] + ["rec_pid=$!"] + lines[k + 1:])
    script = ("set -m\n" + block + "\nwait $rec_pid\nst=$?\nkill %2 %3 %4 %5 %6 2>/dev/null\n"
              "wait\nexit $st\n")
    env = user_env(tmp_path)
    p = subprocess.run(["bash", "-c", script], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=900)
    assert p.returncode == 0, (p.stdout[-2000:], p.stderr[-4000:])
    rec = cwd / "out" / "rec"
    from roadcalc_ros.cli.invert import invert_bag
    from roadcalc_ros.io.bags import read_topic_arrays

    invert_bag(ref_bag, tmp_path / "offline")
    for w in WHEELS:
        t, f = read_topic_arrays(rec, f"/road/{w}/profile")
        t0, f0 = read_topic_arrays(tmp_path / "offline", f"/road/{w}/profile")
        np.testing.assert_array_equal(t, t0)
        np.testing.assert_allclose(f["displacement"], f0["displacement"], rtol=1e-9,
                                   atol=1e-9 * np.abs(f0["displacement"]).max())


def test_pip_install_finds_the_shipped_data_in_its_own_prefix(tmp_path):
    """`pip install .` (setup.py's data_files): drives, vehicles and surrogate from
    <prefix>/share/roadcalc_ros, whatever the working directory."""
    src = tmp_path / "src"
    # the checkout without the four 31 MB drives (the synthetic one stands for them: same route)
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".venv", "build", "out", ".git",
                                                             "*.egg-info", "__pycache__",
                                                             "*_isoC_*"))
    prefix = tmp_path / "prefix"
    # --ignore-installed: pip would otherwise uninstall the venv's roadcalc_ros first
    p = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--ignore-installed",
                        "--prefix", str(prefix), str(src)], capture_output=True,
                       text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    site = next(prefix.glob("lib/python*/site-packages"))
    env = user_env(tmp_path)
    env["PYTHONPATH"] = str(site)
    probe = ("from roadcalc_ros.io.resources import bags_dir; from roadcalc_ros.io.config import "
             "config_dir; import roadcalc_ros; print(roadcalc_ros.__file__); print(bags_dir()); "
             "print(config_dir())")
    cwd = tmp_path / "elsewhere"
    cwd.mkdir()
    p = subprocess.run([sys.executable, "-c", probe], cwd=cwd, env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    pkg, bags, config = p.stdout.split()
    assert pkg.startswith(str(site))
    assert bags == str(prefix / "share" / "roadcalc_ros" / "bags")
    assert config == str(prefix / "share" / "roadcalc_ros" / "config")
    p = subprocess.run([sys.executable, "-m", "roadcalc_ros.cli", "compare", "synthetic_sine_2s",
                        "synthetic_sine_2s"], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0 and str(prefix) in p.stdout, (p.stdout, p.stderr)
