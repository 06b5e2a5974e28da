import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from drjax import losses


def _fixture(seed=0, shape=(2, 6, 7)):
    keys = jax.random.split(jax.random.PRNGKey(seed), 3)
    depth_backbone = 2.0 + 80.0 * jax.random.uniform(keys[0], shape)
    depth_gt = depth_backbone * (1 + 0.2 * jax.random.normal(keys[1], shape))
    residual = 0.1 * jax.random.normal(keys[2], shape)
    valid = jnp.ones(shape, bool).at[0, 0].set(False)
    return residual, depth_backbone, depth_gt, valid


def test_refine_depth_modes():
    np.testing.assert_allclose(losses.refine_depth(jnp.array([10.0]), jnp.array([0.1])), [11.0])
    np.testing.assert_allclose(
        losses.refine_depth(jnp.array([10.0]), jnp.array([0.1]), mode="additive"), [10.1]
    )
    with pytest.raises(ValueError, match="mode"):
        losses.refine_depth(jnp.ones(1), jnp.ones(1), mode="cubic")
    with pytest.raises(ValueError, match="shape mismatch"):
        losses.refine_depth(jnp.ones(2), jnp.ones(3))


@given(scale=st.floats(0.01, 100.0))
def test_relative_loss_is_invariant_to_a_common_depth_scale(scale):
    residual, depth_backbone, depth_gt, valid = _fixture()
    base = losses.relative_depth_loss(residual, depth_backbone, depth_gt, valid)
    scaled = losses.relative_depth_loss(residual, scale * depth_backbone, scale * depth_gt, valid)
    np.testing.assert_allclose(scaled, base, rtol=1e-4)
    assert float(base) > 0


def test_relative_loss_is_zero_for_the_ideal_residual_and_matches_formula():
    residual, depth_backbone, depth_gt, valid = _fixture(1)
    ideal = (depth_gt - depth_backbone) / depth_backbone
    assert float(losses.relative_depth_loss(ideal, depth_backbone, depth_gt, valid)) < 1e-6
    manual = np.abs(ideal - residual)[np.asarray(valid)].mean()
    np.testing.assert_allclose(
        losses.relative_depth_loss(residual, depth_backbone, depth_gt, valid), manual, rtol=1e-5
    )


def test_additive_loss_matches_formula():
    residual, depth_backbone, depth_gt, valid = _fixture(2)
    manual = np.abs(depth_gt - depth_backbone - residual)[np.asarray(valid)].mean()
    np.testing.assert_allclose(
        losses.additive_depth_loss(residual, depth_backbone, depth_gt, valid), manual, rtol=1e-5
    )


def test_empty_mask_gives_zero_not_nan_and_finite_gradients():
    residual, depth_backbone, depth_gt, _ = _fixture(3)
    empty = jnp.zeros_like(depth_gt, bool)
    for loss in (losses.relative_depth_loss, losses.additive_depth_loss):
        assert float(loss(residual, depth_backbone, depth_gt, empty)) == 0.0
        grad = jax.grad(loss)(residual, depth_backbone, depth_gt, empty)
        assert np.all(np.isfinite(grad))


def test_zero_backbone_depth_is_ignored_without_nan():
    residual, depth_backbone, depth_gt, valid = _fixture(4)
    depth_backbone = depth_backbone.at[1, 2].set(0.0)
    value, grad = jax.value_and_grad(losses.relative_depth_loss)(
        residual, depth_backbone, depth_gt, valid
    )
    assert np.isfinite(float(value)) and np.all(np.isfinite(grad))
    assert float(grad[1, 2, 2]) == 0.0


def test_evaluation_mask_honours_max_depth_and_max_disparity():
    depth = jnp.array([5.0, 99.0, 101.0, 0.0, jnp.nan, 3.0])
    disparity = jnp.array([10.0, 4.0, 3.0, 0.0, 5.0, 200.0])
    mask = losses.evaluation_mask(depth, disparity, max_depth=100.0, max_disparity=192.0)
    np.testing.assert_array_equal(mask, [True, True, False, False, False, False])
    mask50 = losses.evaluation_mask(depth, disparity, max_depth=50.0, max_disparity=8.0)
    np.testing.assert_array_equal(mask50, [False, False, False, False, False, False])
    with pytest.raises(ValueError, match="max_depth"):
        losses.evaluation_mask(depth, disparity, max_depth=-1.0)


def test_losses_jit_and_vmap_agree_with_eager():
    args = _fixture(5)
    eager = losses.relative_depth_loss(*args)
    np.testing.assert_allclose(jax.jit(losses.relative_depth_loss)(*args), eager, rtol=1e-6)
    per_image = jax.vmap(losses.relative_depth_loss)(*args)
    assert per_image.shape == (2,)
    manual = [losses.relative_depth_loss(*(a[i] for a in args)) for i in range(2)]
    np.testing.assert_allclose(per_image, manual, rtol=1e-6)
    with pytest.raises(ValueError, match="depth_gt"):
        losses.relative_depth_loss(args[0], args[1], args[2][:1], args[3])
