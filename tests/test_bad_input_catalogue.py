"""The catalogue of bad input (issue: robustness). Each row is one thing a user can get wrong, fed
through the real entry point, `drjax infer`, with --fail-fast: the user sees exactly one line
`drjax infer: error: <file>: <problem>`, the exit status is 2, and no output file is left behind.
The same readers serve `drjax prepare` and `drjax eval`, so the rows hold there too.
"""

import pathlib

import numpy as np
import pytest
from test_infer import BASELINE, FOCAL, save_checkpoint, write_pair

from drjax import cli
from drjax.data import formats


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return save_checkpoint(tmp_path_factory.mktemp("catalogue-ckpt"))


def _truncate(path: pathlib.Path, keep: int) -> None:
    path.write_bytes(path.read_bytes()[:keep])


def _zero_bytes(path: pathlib.Path) -> None:
    path.write_bytes(b"")


def _pfm_header(path: pathlib.Path, header: bytes) -> None:
    path.write_bytes(header + b"\x00" * 64)


def _disparity(path: pathlib.Path, values: np.ndarray) -> None:
    formats.write_pfm(path, values.astype(np.float32))


def _with_value(value):
    def edit(path):
        disparity = formats.read_pfm(path)
        disparity[5:9, 10:20] = value
        _disparity(path, disparity)
    return edit


# (case, which file to break, how, what the line must say)
CATALOGUE = [
    ("zero-byte PNG", "left", _zero_bytes, "empty"),
    ("truncated PNG", "left", lambda p: _truncate(p, 120), "truncated"),
    ("zero-byte PFM", "disp", _zero_bytes, "empty"),
    ("truncated PFM", "disp", lambda p: _truncate(p, 200), "truncated"),
    ("PFM header of 10^6 x 10^6", "disp", lambda p: _pfm_header(p, b"Pf\n1000000 1000000\n-1.0\n"),
     "1000000 x 1000000"),
    ("16-bit PNG as an image", "left",
     lambda p: formats.write_png(p, np.full((40, 72, 3), 4000, np.uint16)), "16-bit"),
    ("grayscale where RGB is expected", "right",
     lambda p: formats.write_png(p, np.zeros((40, 72), np.uint8)), "gray"),
    ("left/right size mismatch", "right",
     lambda p: formats.write_png(p, np.zeros((40, 60, 3), np.uint8)), "60x40"),
    ("disparity of the wrong size", "disp", lambda p: _disparity(p, np.ones((20, 36))), "20"),
    ("NaN disparity", "disp", _with_value(np.nan), "NaN"),
    ("negative disparity", "disp", _with_value(-3.0), "negative"),
]


@pytest.mark.parametrize("case, target, breaker, message", CATALOGUE, ids=[c[0] for c in CATALOGUE])
def test_each_bad_file_gives_one_line_naming_the_file(
    tmp_path, checkpoint, capsys, case, target, breaker, message
):
    inputs = tmp_path / "in"
    write_pair(inputs, "pair")
    broken = {"left": "pair_left.png", "right": "pair_right.png", "disp": "pair_disp.pfm"}[target]
    breaker(inputs / broken)
    out = tmp_path / "out"
    rc = cli.main([
        "infer", "--checkpoint", str(checkpoint), "--left", str(inputs / "*_left.png"),
        "--right", str(inputs / "*_right.png"), "--disparity", str(inputs / "*_disp.pfm"),
        "--focal", str(FOCAL), "--baseline", str(BASELINE), "--out", str(out), "--fail-fast",
    ])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, case
    assert len(lines) == 1, lines
    assert lines[0].startswith("drjax infer: error: "), lines[0]
    assert broken in lines[0], lines[0]
    assert message.lower() in lines[0].lower(), lines[0]
    assert not out.exists() or list(out.iterdir()) == []


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--focal", "0", "--baseline", str(BASELINE)], "focal"),
        (["--focal", str(FOCAL), "--baseline", "-0.5"], "baseline"),
        (["--focal", "nan", "--baseline", str(BASELINE)], "focal"),
        (["--baseline", str(BASELINE)], "calib"),
    ],
)
def test_bad_calibration_flags(tmp_path, checkpoint, capsys, flags, message):
    write_pair(tmp_path, "pair")
    rc = cli.main(["infer", "--checkpoint", str(checkpoint), "--left", str(tmp_path / "*_left.png"),
                   "--right", str(tmp_path / "*_right.png"), "--out", str(tmp_path / "out"),
                   *flags])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and message in err[0], err


def test_empty_input_folder(tmp_path, checkpoint, capsys):
    (tmp_path / "empty").mkdir()
    rc = cli.main(["infer", "--checkpoint", str(checkpoint), "--left",
                   str(tmp_path / "empty" / "*.png"), "--right", str(tmp_path / "empty" / "*.png"),
                   "--focal", "100", "--baseline", "0.5", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "empty" in err[0] and "no left image files match" in err[0]


def test_checkpoint_problems(tmp_path, checkpoint, capsys):
    write_pair(tmp_path, "pair")
    common = ["--left", str(tmp_path / "*_left.png"), "--right", str(tmp_path / "*_right.png"),
              "--focal", "100", "--baseline", "0.5", "--out", str(tmp_path / "out")]
    # Not a workdir at all.
    rc = cli.main(["infer", "--checkpoint", str(tmp_path / "nowhere"), *common])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "nowhere" in err[0], err
    # A workdir whose only checkpoint was half-written (killed before Orbax finalised it).
    half = tmp_path / "half"
    (half / "checkpoints").mkdir(parents=True)
    (half / "config.json").write_text((pathlib.Path(checkpoint) / "config.json").read_text())
    (half / "checkpoints" / "7.orbax-checkpoint-tmp-123").mkdir()
    rc = cli.main(["infer", "--checkpoint", str(half), *common])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "half" in err[0] and "checkpoint" in err[0], err
    assert not (tmp_path / "out").exists() or list((tmp_path / "out").iterdir()) == []


def test_infinite_disparity_is_the_no_estimate_marker_not_an_error(tmp_path, checkpoint, capsys):
    """Middlebury writes inf (KITTI 0) where there is no estimate: such pixels are filled."""
    write_pair(tmp_path, "pair")
    _with_value(np.inf)(tmp_path / "pair_disp.pfm")
    rc = cli.main(["infer", "--checkpoint", str(checkpoint), "--left", str(tmp_path / "*_left.png"),
                   "--right", str(tmp_path / "*_right.png"), "--disparity",
                   str(tmp_path / "*_disp.pfm"), "--focal", str(FOCAL), "--baseline",
                   str(BASELINE), "--out", str(tmp_path / "out"), "--format", "npy",
                   "--save-backbone"])
    assert rc == 0, capsys.readouterr().err
    backbone = np.load(tmp_path / "out" / "pair_left.backbone.npy")
    assert np.all(np.isfinite(backbone)) and np.all(backbone > 0)
    np.testing.assert_allclose(backbone[5:9, 10:20], FOCAL * BASELINE / 4, rtol=1e-5)
