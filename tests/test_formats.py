"""File formats: PFM, 8/16-bit PNG, KITTI and Middlebury calibration, and their bad inputs."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from drjax.data import formats
from drjax.errors import InputError

_ZERO = "0.000000e+00"
KITTI_CALIB = "\n".join(
    [
        "calib_time: 09-Jan-2012 13:57:47",
        "corner_dist: 9.950000e-02",
        f"P_rect_00: 7.215377e+02 {_ZERO} 6.095593e+02 {_ZERO} {_ZERO} 7.215377e+02 1.728540e+02 "
        f"{_ZERO} {_ZERO} {_ZERO} 1.000000e+00 {_ZERO}",
        f"P_rect_02: 7.215377e+02 {_ZERO} 6.095593e+02 4.485728e+01 {_ZERO} 7.215377e+02 "
        f"1.728540e+02 2.163791e-01 {_ZERO} {_ZERO} 1.000000e+00 2.745884e-03",
        f"P_rect_03: 7.215377e+02 {_ZERO} 6.095593e+02 -3.395242e+02 {_ZERO} 7.215377e+02 "
        f"1.728540e+02 2.199936e+00 {_ZERO} {_ZERO} 1.000000e+00 2.729905e-03",
        "",
    ]
)

MIDDLEBURY_CALIB = """cam0=[4161.221 0 1445.577; 0 4161.221 984.686; 0 0 1]
cam1=[4161.221 0 1654.636; 0 4161.221 984.686; 0 0 1]
doffs=209.059
baseline=176.252
width=2880
height=1988
ndisp=280
isint=0
vmin=27
vmax=260
dyavg=0
dymax=0
"""


# --- PFM ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("shape", [(3, 5), (4, 2, 3)])
def test_pfm_round_trip_both_byte_orders(tmp_path, little_endian, shape):
    array = np.random.default_rng(0).normal(size=shape).astype(np.float32)
    path = formats.write_pfm(tmp_path / "x.pfm", array, little_endian=little_endian)
    np.testing.assert_array_equal(formats.read_pfm(path), array)
    assert path.read_bytes().split(b"\n")[2] == (b"-1.0" if little_endian else b"1.0")


def test_pfm_hand_written_big_endian_rows_bottom_up(tmp_path):
    # 2 x 2, scale +1 (big-endian); the first stored row is the image's bottom row.
    body = np.array([[3.0, 4.0], [1.0, 2.0]], ">f4").tobytes()
    path = tmp_path / "hand.pfm"
    path.write_bytes(b"Pf\n2 2\n1.0\n" + body)
    np.testing.assert_array_equal(formats.read_pfm(path), [[1.0, 2.0], [3.0, 4.0]])
    little = np.array([[3.0, 4.0], [1.0, 2.0]], "<f4").tobytes()
    path.write_bytes(b"Pf 2 2 -0.5 " + little)  # one-line header, whitespace separated
    np.testing.assert_array_equal(formats.read_pfm(path), [[1.0, 2.0], [3.0, 4.0]])


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "file is empty"),
        (b"P6\n2 2\n255\n" + bytes(12), "not a PFM file"),
        (
            b"Pf\n2 2\n-1.0\n" + bytes(10),
            "truncated PFM: header says 2 x 2 x 1 float32 \\(16 bytes\\) but only 10",
        ),
        (b"Pf\n1000000 1000000\n-1.0\n" + bytes(64), "claims 1000000 x 1000000 pixels"),
        (b"Pf\ntwo 2\n-1.0\n" + bytes(16), "bad PFM header"),
        (b"Pf\n2 2\n0\n" + bytes(16), "bad PFM scale"),
        (b"Pf\n-2 2\n-1\n" + bytes(16), "claims -2 x 2 pixels"),
    ],
)
def test_bad_pfm_files_name_the_file_and_problem(tmp_path, content, message):
    path = tmp_path / "bad.pfm"
    path.write_bytes(content)
    with pytest.raises(InputError, match=message) as info:
        formats.read_pfm(path)
    assert str(path) in str(info.value) and info.value.path == str(path)


def test_absurd_pfm_header_is_refused_before_allocating(tmp_path):
    import tracemalloc

    path = tmp_path / "huge.pfm"
    path.write_bytes(b"PF\n60000 60000\n-1.0\n" + bytes(100))  # would be 43 GB
    tracemalloc.start()
    with pytest.raises(InputError, match="truncated PFM"):
        formats.read_pfm(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 1_000_000


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        formats.read_pfm(tmp_path / "none.pfm")
    with pytest.raises(InputError, match="is a folder"):
        formats.read_rgb(tmp_path)


# --- PNG ----------------------------------------------------------------------------------------


def test_png_rgb_gray_and_16_bit_round_trips(tmp_path):
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)
    gray = rng.integers(0, 256, (5, 7), dtype=np.uint8)
    deep = rng.integers(0, 65536, (5, 7), dtype=np.uint16)
    np.testing.assert_array_equal(formats.read_rgb(formats.write_png(tmp_path / "c.png", rgb)), rgb)
    np.testing.assert_array_equal(
        formats.read_gray8(formats.write_png(tmp_path / "g.png", gray)), gray
    )
    np.testing.assert_array_equal(
        formats.read_png16(formats.write_png(tmp_path / "d.png", deep)), deep
    )


def test_kitti_disparity_png_is_value_over_256_with_zero_invalid(tmp_path):
    raw = np.array([[0, 256, 512], [65535, 128, 0]], np.uint16)
    formats.write_png(tmp_path / "k.png", raw)
    disparity, valid = formats.read_kitti_disparity(tmp_path / "k.png")
    np.testing.assert_array_equal(disparity, [[0, 1, 2], [65535 / 256, 0.5, 0]])
    np.testing.assert_array_equal(valid, [[0, 1, 1], [1, 1, 0]])
    path = formats.write_kitti_disparity(tmp_path / "w.png", [[np.nan, -1.0, 3.25]])
    np.testing.assert_array_equal(formats.read_png16(path), [[0, 0, 832]])


def test_png_bit_depth_and_channel_confusion_is_explained(tmp_path):
    deep = formats.write_png(tmp_path / "deep.png", np.ones((4, 4), np.uint16))
    gray = formats.write_png(tmp_path / "gray.png", np.ones((4, 4), np.uint8))
    colour = formats.write_png(tmp_path / "colour.png", np.ones((4, 4, 3), np.uint8))
    with pytest.raises(InputError, match=r"deep\.png: is a 16-bit image, expected an 8-bit RGB"):
        formats.read_rgb(deep)
    with pytest.raises(InputError, match=r"gray\.png: is a grayscale image, expected RGB"):
        formats.read_rgb(gray)
    with pytest.raises(InputError, match=r"gray\.png: is an 8-bit image, expected a 16-bit"):
        formats.read_png16(gray)
    with pytest.raises(InputError, match=r"colour\.png: is an 8-bit image, expected a 16-bit"):
        formats.read_kitti_disparity(colour)
    with pytest.raises(InputError, match=r"deep\.png: is a 16-bit image, expected 8-bit"):
        formats.read_gray8(deep)


@pytest.mark.parametrize("cut", ["empty", "half", "no_end"])
def test_truncated_and_empty_png_name_the_file(tmp_path, cut):
    data = formats.encode_png(
        np.random.default_rng(0).integers(0, 256, (20, 20, 3), dtype=np.uint8)
    )
    data = {"empty": b"", "half": data[: len(data) // 2], "no_end": data[:-12]}[cut]
    path = tmp_path / "cut.png"
    path.write_bytes(data)
    message = {"empty": "file is empty", "half": "truncated PNG", "no_end": "truncated PNG"}[cut]
    with pytest.raises(InputError, match=message) as info:
        formats.read_rgb(path)
    assert str(path) in str(info.value)


def test_not_an_image(tmp_path):
    path = tmp_path / "notes.png"
    path.write_text("hello")
    with pytest.raises(InputError, match="not a PNG"):
        formats.read_rgb(path)


def test_unicode_and_spaces_in_paths(tmp_path):
    folder = tmp_path / "my dätä 立体"
    folder.mkdir()
    image = np.full((3, 4, 3), 7, np.uint8)
    np.testing.assert_array_equal(
        formats.read_rgb(formats.write_png(folder / "left ü.png", image)), image
    )
    np.testing.assert_array_equal(
        formats.read_pfm(formats.write_pfm(folder / "d é.pfm", image[..., 0])), image[..., 0]
    )


def test_writes_are_atomic(tmp_path, monkeypatch):
    target = tmp_path / "x.pfm"
    formats.write_pfm(target, np.ones((2, 2)))
    before = target.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    from drjax import atomic_files  # the one write-then-rename formats writes through

    monkeypatch.setattr(atomic_files.os, "replace", broken)
    with pytest.raises(OSError, match="disk full"):
        formats.write_pfm(target, np.zeros((3, 3)))
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["x.pfm"]


# --- calibration --------------------------------------------------------------------------------


def test_kitti_calibration_from_p_rect_02_03(tmp_path):
    path = tmp_path / "000000.txt"
    path.write_text(KITTI_CALIB)
    calib = formats.read_kitti_calibration(path)
    assert calib.focal == pytest.approx(721.5377)
    assert calib.baseline == pytest.approx((44.85728 + 339.5242) / 721.5377)  # 0.5327 m
    assert 0.53 < calib.baseline < 0.54 and calib.doffs == 0.0
    assert formats.read_calibration_file(path) == calib


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("P_rect_03", "P_rect_13"), "field 'P_rect_03' is missing"),
        (lambda t: t.replace("2.729905e-03", ""), "'P_rect_03' has 11 numbers, expected 12"),
        (lambda t: t.replace("-3.395242e+02", "abc"), "'P_rect_03' is not a list of numbers"),
        (lambda t: t.replace("-3.395242e+02", "4.485728e+01"), "baseline must be positive"),
    ],
)
def test_bad_kitti_calibration(tmp_path, edit, message):
    path = tmp_path / "calib_cam_to_cam.txt"
    path.write_text(edit(KITTI_CALIB))
    with pytest.raises(InputError, match=message) as info:
        formats.read_kitti_calibration(path)
    assert str(path) in str(info.value)


def test_middlebury_calibration_every_field(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(MIDDLEBURY_CALIB)
    calib = formats.read_middlebury_calibration(path)
    assert calib.calibration.focal == pytest.approx(4161.221)
    assert calib.calibration.baseline == pytest.approx(0.176252)  # mm -> m
    assert calib.calibration.doffs == pytest.approx(209.059)
    assert (calib.width, calib.height, calib.ndisp, calib.isint) == (2880, 1988, 280, 0)
    assert (calib.vmin, calib.vmax, calib.dyavg, calib.dymax) == (27.0, 260.0, 0.0, 0.0)
    assert calib.cam1[0, 2] == pytest.approx(1654.636)
    # Without doffs it is cam1's cx minus cam0's.
    path.write_text(MIDDLEBURY_CALIB.replace("doffs=209.059\n", ""))
    assert formats.read_middlebury_calibration(path).calibration.doffs == pytest.approx(209.059)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("baseline=176.252\n", ""), "field 'baseline' is missing"),
        (lambda t: t.replace("cam0=", "camX="), "field 'cam0' is missing"),
        (lambda t: t.replace("baseline=176.252", "baseline=-3"), "baseline must be positive"),
        (lambda t: t.replace("4161.221 0 1445.577", "0 0 1445.577"), "focal must be positive"),
        (lambda t: t.replace("ndisp=280", "ndisp=many"), "'ndisp' is not a list of numbers"),
    ],
)
def test_bad_middlebury_calibration(tmp_path, edit, message):
    path = tmp_path / "calib.txt"
    path.write_text(edit(MIDDLEBURY_CALIB))
    with pytest.raises(InputError, match=message) as info:
        formats.read_middlebury_calibration(path)
    assert str(path) in str(info.value)


def test_unknown_calibration_format(tmp_path):
    path = tmp_path / "cam.yaml"
    path.write_text("fx: 700\n")
    with pytest.raises(InputError, match="unknown calibration format"):
        formats.read_calibration_file(path)


def test_corrupt_png_body(tmp_path):
    data = bytearray(
        formats.encode_png(np.random.default_rng(2).integers(0, 256, (16, 16, 3), dtype=np.uint8))
    )
    data[40:80] = bytes(40)  # garble the image data, keep the IEND chunk
    path = tmp_path / "garbled.png"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match=r"garbled\.png: cannot decode the image"):
        formats.read_rgb(path)


# --- property-based: any bytes give an array or a clear InputError, never another exception -----


@given(
    array=hnp.arrays(
        np.float32,
        st.tuples(st.integers(1, 6), st.integers(1, 6)),
        elements=st.floats(-1e6, 1e6, width=32, allow_nan=False),
    ),
    little_endian=st.booleans(),
)
def test_pfm_round_trip_property(tmp_path_factory, array, little_endian):
    path = tmp_path_factory.mktemp("pfm") / "p.pfm"
    formats.write_pfm(path, array, little_endian=little_endian)
    np.testing.assert_array_equal(formats.read_pfm(path), array)


@given(
    prefix=st.sampled_from([b"Pf\n", b"PF\n", b"Pf 3 2 -1\n", b"\x89PNG\r\n\x1a\n", b""]),
    body=st.binary(max_size=200),
)
def test_random_bytes_give_an_array_or_an_input_error(tmp_path_factory, prefix, body):
    folder = tmp_path_factory.mktemp("junk")
    for name, read in (
        ("j.pfm", formats.read_pfm),
        ("j.png", formats.read_rgb),
        ("k.png", formats.read_png16),
    ):
        path = folder / name
        path.write_bytes(prefix + body)
        try:
            result = read(path)
        except InputError as err:
            assert str(path) in str(err)
        else:
            assert isinstance(result, np.ndarray) and result.size > 0
