"""launch/train_backbone.sh against the real stage table, with a `drjax` on PATH that only
records its arguments: the order of the stages, what each starts from, and the soup at the end."""

import os
import pathlib
import shlex
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[1]


def test_the_script_trains_every_shipped_row_then_ships_the_soup(tmp_path):
    log = tmp_path / "calls"
    fake = tmp_path / "bin" / "drjax"
    fake.parent.mkdir()
    fake.write_text(f'#!/usr/bin/env bash\nprintf "%q " "$@" >> {log}\necho >> {log}\n')
    fake.chmod(0o755)
    env = {**os.environ, "PATH": f"{fake.parent}{os.pathsep}{os.environ['PATH']}",
           "PYTHON": sys.executable, "DRJAX_WEIGHTS_OUT": str(tmp_path / "out")}
    work = tmp_path / "w"
    subprocess.run(["bash", "launch/train_backbone.sh", str(work)], cwd=REPO, env=env,
                   check=True, capture_output=True, timeout=120)
    calls = [shlex.split(line) for line in log.read_text().splitlines()]

    def flag(call, name):
        return next(arg.split("=", 1)[1] if "=" in arg else call[call.index(arg) + 1]
                    for arg in call if arg.split("=", 1)[0] == name)

    trains = [c for c in calls if c[0] == "train"]
    stages = [flag(c, "--config").rsplit("stage=", 1)[1] for c in trains]
    assert stages == [str(n) for n in range(1, 22)] + ["rich_long"]
    # Stage 21 and its soup partner both start from stage 20, each on its own scenes.
    assert flag(trains[20], "--config.train.init_from") == f"{work}/stage20"
    assert flag(trains[21], "--config.train.init_from") == f"{work}/stage20"
    assert flag(trains[21], "--config.data.dir") == f"{work}/stagerich_long-data"
    prepares = {flag(c, "--seed"): c for c in calls if c[0] == "prepare"}
    assert flag(prepares["74"], "--camera-mismatch") == "0.5"
    assert flag(prepares["71"], "--world") == "mixed" and "--camera-mismatch" not in prepares["71"]
    # Evaluated and shipped: 0.5 x rich_long + 0.5 x stage 21, recorded as stage 21.
    evaluate = next(c for c in calls if c[:2] == ["backbone", "evaluate"])
    assert flag(evaluate, "--backbone-checkpoint") == f"{work}/soup"
    shipped = calls[-1]
    assert shipped[:2] == ["backbone", "interpolate"] and flag(shipped, "--alpha") == "0.5"
    assert flag(shipped, "--start") == f"{work}/stagerich_long-weights"
    assert flag(shipped, "--end") == f"{work}/stage21-weights"
    assert flag(shipped, "--out") == str(tmp_path / "out") and flag(shipped, "--stage") == "21"
