"""launch/paper_offline.sh end to end on the quick mode: start in the background, wait, pack the
records into one archive that unpacks as docs/learned/paper_runs does."""

import json
import os
import pathlib
import subprocess
import sys
import tarfile

import pytest
from _tiny_backbone import write_tiny_weights

REPO = pathlib.Path(__file__).resolve().parents[1]


def script(*args, env):
    return subprocess.run(["bash", "launch/paper_offline.sh", *args], cwd=REPO, env=env,
                          check=True, capture_output=True, text=True, timeout=600).stdout


@pytest.mark.slow
def test_start_wait_pack_brings_back_the_records_of_the_runs_asked_for(tmp_path):
    weights = write_tiny_weights(tmp_path / "weights")
    (tmp_path / "wheels").mkdir()  # the machine lacks nothing here
    (tmp_path / "records").mkdir()  # the quick recipe has no committed records
    env = {**os.environ, "PAPER_RECORDS": str(tmp_path / "records"),
           "PATH": f"{pathlib.Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    out = tmp_path / "out"
    started = script("start", str(tmp_path / "wheels"), str(out), "budget", "--quick",
                     "--height", "48", "--width", "96", "--backbone-checkpoint", str(weights),
                     env=env)
    assert "started: --runs budget" in started
    assert "finished" in script("wait", str(out), "500", env=env)
    assert "packed" in script("pack", str(out), env=env)
    with tarfile.open(out / "paper_runs.tgz") as archive:
        archive.extractall(tmp_path / "home", filter="data")
    budget = tmp_path / "home" / "paper_runs" / "budget"
    run = json.loads((budget / "run.json").read_text())
    assert run["steps"] >= 1 and run["quick"] and run["wall_seconds"] > 0
    assert json.loads((budget / "curve.json").read_text())["budget"] >= 1
    assert not (tmp_path / "home" / "paper_runs" / "M").exists()  # only the runs asked for
    assert "usage" in subprocess.run(["bash", "launch/paper_offline.sh"], cwd=REPO,
                                     capture_output=True, text=True).stderr
