"""Output writers: exact round trips, units, invalid markers and atomicity."""

import pathlib

import cv2
import numpy as np
import pytest

from drjax import writers


def _depth(height=6, width=8):
    depth = np.linspace(1.0, 80.0, height * width, dtype=np.float32).reshape(height, width)
    depth[0, 0] = np.nan
    depth[0, 1] = -3.0
    depth[0, 2] = 0.0
    depth[1, 0] = np.inf
    return depth


def _read_pfm(path):
    data = pathlib.Path(path).read_bytes()
    kind, size, scale, rest = data.split(b"\n", 3)
    width, height = map(int, size.split())
    assert kind == b"Pf" and float(scale) < 0  # little endian
    return np.frombuffer(rest, "<f4").reshape(height, width)[::-1]


def test_npy_is_float32_metres_with_zero_for_invalid(tmp_path):
    path = writers.write_npy(tmp_path / "a.npy", _depth())
    back = np.load(path)
    assert back.dtype == np.float32 and back.shape == (6, 8)
    assert back[0, 0] == 0 and back[0, 1] == 0 and back[1, 0] == 0
    np.testing.assert_array_equal(back[2:], _depth()[2:])


def test_png16_is_uint16_millimetres_and_saturates(tmp_path):
    depth = np.array([[0.0, 1.2344, 12.0], [65.535, 70.0, np.nan]], np.float32)
    path = writers.write_png16(tmp_path / "a.png", depth)
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, [[0, 1234, 12000], [65535, 65535, 0]])


def test_pfm_round_trip_keeps_row_order(tmp_path):
    depth = _depth()
    path = writers.write_pfm(tmp_path / "a.pfm", depth)
    back = _read_pfm(path)
    np.testing.assert_array_equal(back, writers.clean_depth(depth))
    assert back[5, 7] == pytest.approx(80.0)


def test_ply_back_projects_valid_pixels_with_colours(tmp_path):
    depth = np.zeros((4, 5), np.float32)
    depth[3, 4] = 2.0
    depth[1, 2] = 10.0
    image = np.zeros((4, 5, 3), np.uint8)
    image[3, 4] = (255, 10, 20)
    path = writers.write_ply(tmp_path / "a.ply", depth, image, focal=100.0, principal_point=(2, 1))
    data = path.read_bytes()
    header, body = data.split(b"end_header\n")
    assert b"element vertex 2" in header
    vertex = np.frombuffer(
        body, [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")]
    )
    assert len(vertex) == 2
    far = vertex[vertex["z"] == 10.0][0]
    assert (far["x"], far["y"]) == (0.0, 0.0)  # the principal point lies on the optical axis
    near = vertex[vertex["z"] == 2.0][0]
    assert near["x"] == pytest.approx((4 - 2) * 2.0 / 100.0)
    assert near["y"] == pytest.approx((3 - 1) * 2.0 / 100.0)
    assert (near["r"], near["g"], near["b"]) == (255, 10, 20)


def test_preview_puts_shading_beside_colourised_depth(tmp_path):
    depth = np.full((10, 12), 5.0, np.float32)
    depth[:, 6:] = 20.0  # one depth edge
    path = writers.write_preview(tmp_path / "a_preview.png", depth)
    back = cv2.imread(str(path), cv2.IMREAD_COLOR)[..., ::-1]
    assert back.shape == (10, 24, 3)
    shade = back[:, 12:, 0]
    assert shade[:, 0].min() == 255  # flat surface: brightest
    assert shade[:, 6].max() < 10  # at the edge: dark
    colour = back[:, :12]
    assert not np.array_equal(colour[0, 0], colour[0, 11])  # near and far get different colours


def test_write_outputs_names_every_format_and_backbone(tmp_path):
    image = np.full((6, 8, 3), 100, np.uint8)
    paths = writers.write_depth_outputs(
        tmp_path, "scene 1", _depth(), image=image, focal=50.0, backbone_depth=_depth() * 2
    )
    names = sorted(p.name for p in paths)
    assert names == sorted(
        ["scene 1.npy", "scene 1.png", "scene 1.pfm", "scene 1.ply", "scene 1_preview.png",
         "scene 1.backbone.npy"]
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # no temporaries left
    np.testing.assert_allclose(np.load(tmp_path / "scene 1.backbone.npy")[3], _depth()[3] * 2)


def test_unicode_and_spaces_in_paths(tmp_path):
    folder = tmp_path / "tiefe ümlaut 深度"
    folder.mkdir()
    writers.write_depth_outputs(folder, "bild é", _depth(), formats=("png16", "preview"))
    back = cv2.imdecode(np.fromfile(folder / "bild é.png", np.uint8), cv2.IMREAD_UNCHANGED)
    assert back.dtype == np.uint16 and back[2, 0] == round(float(_depth()[2, 0]) * 1000)


def test_failed_write_leaves_neither_file_nor_temporary(tmp_path):
    final = tmp_path / "x.npy"
    final.write_bytes(b"old complete file")
    with pytest.raises(RuntimeError, match="disk gone"):
        with writers.atomic_output(final) as temp:
            temp.write_bytes(b"half")
            raise RuntimeError("disk gone")
    assert final.read_bytes() == b"old complete file"
    assert [p.name for p in tmp_path.iterdir()] == ["x.npy"]


def test_stale_temporaries_are_removed_and_outputs_kept(tmp_path):
    (tmp_path / ".a.npy.k2j3h4.tmp").write_bytes(b"half")
    (tmp_path / "a.npy").write_bytes(b"done")
    (tmp_path / "notes.tmp").write_bytes(b"user file, not ours")
    removed = writers.remove_stale_temporaries(tmp_path)
    assert [p.name for p in removed] == [".a.npy.k2j3h4.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npy", "notes.tmp"]


def test_unknown_format_is_refused():
    with pytest.raises(ValueError, match="unknown output format.*tiff"):
        writers.check_formats(["npy", "tiff"])
