"""drjax.shading (pure) and drjax.figures (PNG writers)."""

import matplotlib.image
import numpy as np
import pytest

from drjax import figures, shading


def test_shading_of_a_plane_is_constant():
    rows, cols = np.mgrid[0:12, 0:20].astype(np.float32)
    depth = 10.0 + 0.3 * cols - 0.4 * rows  # gradient norm 0.5 m/px everywhere
    image = np.asarray(shading.shading_image(depth, epsilon=0.5))
    np.testing.assert_allclose(image, 1.0, rtol=1e-5)
    magnitude = np.asarray(shading.depth_gradient_magnitude(depth[None]))
    assert magnitude.shape == (1, 12, 20)
    np.testing.assert_allclose(magnitude, 0.5, rtol=1e-5)


def test_shading_is_dark_at_a_depth_edge():
    depth = np.full((8, 16), 20.0, np.float32)
    depth[:, 8:] = 40.0
    image = np.asarray(shading.shading_image(depth, epsilon=0.1))
    assert image[:, 0].min() == pytest.approx(10.0)  # flat: 1 / epsilon
    assert image[:, 7:9].max() < 0.11  # |grad Z| = 10 m/px at the step


def test_shading_rejects_bad_input():
    with pytest.raises(ValueError, match="at least 2x2"):
        shading.shading_image(np.ones((1, 5)))
    with pytest.raises(ValueError, match="epsilon"):
        shading.shading_image(np.ones((3, 3)), epsilon=0.0)


def test_normalize_for_display_shares_one_stretch():
    low = np.linspace(0.0, 1.0, 64).reshape(8, 8)
    stacked = np.stack([low, 2.0 * low])
    stacked[0, 0, 0] = np.nan
    shown = np.asarray(shading.normalize_for_display(stacked, lower_percentile=0,
                                                     upper_percentile=100))
    assert shown.min() == 0.0 and shown.max() == 1.0
    assert shown[0, 0, 0] == 0.0  # NaN maps to black
    assert shown[0].mean() < shown[1].mean()  # the same stretch for both images
    np.testing.assert_allclose(shown[1, -1, -1], 1.0)
    np.testing.assert_allclose(shown[0, -1, -1], 0.5)
    with pytest.raises(ValueError, match="percentile"):
        shading.normalize_for_display(low, lower_percentile=50, upper_percentile=10)


def test_quadratic_plot_writes_a_png(tmp_path):
    centres = np.arange(20) + 0.5
    medians = {"SGBM": 0.01 * centres**2, "SGBM + DR": 0.005 * centres**2}
    medians["SGBM"][3] = np.nan
    coefficients = {"SGBM": (0.01, 0.0, 0.0), "SGBM + DR": (0.005, 0.0, 0.0)}
    path = figures.quadratic_plot(tmp_path / "quadratic.png", centres, medians, coefficients)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pixels = matplotlib.image.imread(path)
    assert pixels.ndim == 3 and pixels.shape[1] > 300 and pixels[..., :3].std() > 0.05
    assert [p.name for p in tmp_path.iterdir()] == ["quadratic.png"]


def test_shading_panel_lays_out_three_columns(tmp_path):
    rng = np.random.default_rng(0)
    left = rng.integers(0, 256, (32, 64, 3), dtype=np.uint8)
    flat = np.ones((32, 64))
    rows = [("a", [left, flat, 0.5 * flat]), ("b", [left, 0.2 * flat, flat])]
    pixels = matplotlib.image.imread(figures.shading_panel(tmp_path / "s.png", rows))
    height, width = pixels.shape[:2]
    assert width > 2 * height * 0.9  # three 2:1 panels side by side, two rows
    with pytest.raises(ValueError, match="at least one row"):
        figures.shading_panel(tmp_path / "empty.png", [])
    with pytest.raises(ValueError, match="3 panels"):
        figures.shading_panel(tmp_path / "bad.png", [("a", [left, flat])])


def test_bar_plot(tmp_path):
    path = figures.bar_plot(tmp_path / "bars.png", {"multiplicative": -0.1, "additive": -0.02},
                            ylabel="relative change", title="ablation")
    assert matplotlib.image.imread(path).shape[0] > 100
