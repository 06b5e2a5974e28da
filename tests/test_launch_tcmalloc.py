"""launch/with_tcmalloc.sh: preloads tcmalloc where ldconfig knows it, runs the command as it is
elsewhere, and passes the command's exit status through."""

import os
import pathlib
import subprocess

import pytest

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "launch" / "with_tcmalloc.sh"
LIBRARY = "/opt/fake/libtcmalloc_minimal.so.4"


def _run(tmp_path, ldconfig_lines, *command, **env):
    """Runs the script with a stand-in `ldconfig -p` that prints `ldconfig_lines`."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    fake = bin_dir / "ldconfig"
    fake.write_text("#!/bin/sh\ncat <<'END'\n" + "".join(f"{line}\n" for line in ldconfig_lines)
                    + "END\n")
    fake.chmod(0o755)
    environ = {k: v for k, v in os.environ.items()
               if k not in ("LD_PRELOAD", "TCMALLOC_RELEASE_RATE")}
    environ.update(env, PATH=f"{bin_dir}{os.pathsep}{environ['PATH']}")
    return subprocess.run(["bash", str(SCRIPT), *command], capture_output=True, text=True,
                          env=environ, timeout=60)


def test_the_library_ldconfig_lists_is_preloaded_and_told_to_keep_its_memory(tmp_path):
    lines = ["\tlibtcmalloc_minimal_debug.so.4 (libc6,x86-64) => /opt/fake/debug.so.4",
             f"\tlibtcmalloc_minimal.so.4 (libc6,x86-64) => {LIBRARY}"]
    done = _run(tmp_path, lines, "printenv", "LD_PRELOAD", "TCMALLOC_RELEASE_RATE")
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [LIBRARY, "0"]


def test_a_users_preload_and_release_rate_are_kept(tmp_path):
    lines = [f"\tlibtcmalloc_minimal.so.4 (libc6,x86-64) => {LIBRARY}"]
    done = _run(tmp_path, lines, "printenv", "LD_PRELOAD", "TCMALLOC_RELEASE_RATE",
                LD_PRELOAD="/opt/fake/mine.so", TCMALLOC_RELEASE_RATE="2")
    assert done.stdout.split() == [f"{LIBRARY}:/opt/fake/mine.so", "2"]


def test_without_the_library_the_command_runs_as_it_is_with_a_note(tmp_path):
    done = _run(tmp_path, ["\tlibc.so.6 (libc6,x86-64) => /lib/libc.so.6"], "printenv",
                "LD_PRELOAD")
    assert done.returncode == 1 and done.stdout == ""  # printenv: the variable is not set
    assert "libtcmalloc-minimal4" in done.stderr and "system allocator" in done.stderr


@pytest.mark.parametrize("status", [0, 3])
def test_the_commands_exit_status_comes_through(tmp_path, status):
    lines = [f"\tlibtcmalloc_minimal.so.4 (libc6,x86-64) => {LIBRARY}"]
    done = _run(tmp_path, lines, "sh", "-c", f"exit {status}")
    assert done.returncode == status


def test_no_command_is_a_usage_error(tmp_path):
    done = _run(tmp_path, [])
    assert done.returncode == 2 and "usage" in done.stderr
