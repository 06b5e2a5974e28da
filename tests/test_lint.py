"""The code passes the linter the project configures (pyproject.toml [tool.ruff]).

Without a test the rules rot: 99 findings had piled up before this test existed. The version
range is pinned in the test extra because a new ruff release can add rules to a selected family.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CHECKED = ("drjax", "tests", "examples", "launch")


def test_ruff_finds_nothing():
    result = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache",
                             "--output-format", "concise", *CHECKED],
                            cwd=REPO, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
