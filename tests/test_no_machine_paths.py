"""No file of the repository names a folder of the machine it was made on: manifests, results
and docs say where things are relative to the run or the checkout, so they read the same in
every clone."""

import pathlib
import re
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
# A machine's own folders, not part of a URL or of a longer relative path.
MACHINE = re.compile(r"(?<![\w.:/~-])/(?:work|root|home/[A-Za-z_][\w.-]*|Users/[\w.-]+)/")
# Temporary folders are fine in a test or an example command, not in a recorded result.
TEMPORARY = re.compile(r"(?<![\w.:/~-])/tmp/")
RECORDS = (".json", ".jsonl", ".csv")
BINARY = (".msgpack", ".png", ".jpg", ".npy", ".pfm", ".gz", ".array_record")


def _repository_files() -> list[pathlib.Path]:
    try:
        listed = subprocess.run(
            ["git", "-C", str(REPO), "ls-files", "--cached", "--others", "--exclude-standard"],
            capture_output=True, text=True, check=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    files = [REPO / name for name in listed if name]
    return [path for path in files if path.is_file() and not path.name.endswith(BINARY)
            and path != pathlib.Path(__file__).resolve()]


def test_no_file_holds_an_absolute_path_of_a_machine():
    offending = []
    for path in _repository_files():
        text = path.read_text(errors="replace")
        patterns = (MACHINE, TEMPORARY) if path.suffix in RECORDS else (MACHINE,)
        for pattern in patterns:
            for match in pattern.finditer(text):
                line = text.count("\n", 0, match.start()) + 1
                offending.append(f"{path.relative_to(REPO)}:{line}: {match.group(0)}...")
    assert not offending, "machine paths in the repository:\n" + "\n".join(offending[:20])


def test_the_check_catches_what_it_should():
    # Built from parts so that this file itself names no machine path.
    assert MACHINE.search('"data": "/' + 'work/runs/s20/data53"')
    assert MACHINE.search("cd /" + "home/alice/drjax")
    assert TEMPORARY.search('"figure": "/tmp/s2/bench.png"')
    assert not MACHINE.search("https://example.org/" + "work/x and runs/s20/data53")
