"""What trains the learned backbone: its losses and its photometric augmentation (all pure).

Two regimes (the paper's Table 3):
- "disparity": smooth L1 on disparity (px), the two-step regime a refiner is trained on top of.
- "depth": smooth L1 on depth Z = f b / (d + doffs) (metres), the one-step, Pseudo-LiDAR++-style
  regime that optimises depth directly.
Both add a cross-entropy term on the 1/4-resolution disparity distribution against a "two-hot"
label (the true disparity split between its two neighbouring bins), which keeps soft-argmin from
collapsing to one disparity.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from drjax import losses

LOSS_TYPES = ("disparity", "depth")
LOSS_REDUCTIONS = ("pixel", "image")


def smooth_l1(error: ArrayLike, beta: float = 1.0) -> jax.Array:
    """Huber-style smooth L1 of `error` (elementwise): quadratic below `beta`, linear above."""
    magnitude = jnp.abs(jnp.asarray(error))
    return jnp.where(magnitude < beta, 0.5 * magnitude**2 / beta, magnitude - 0.5 * beta)


def two_hot_cross_entropy(logits: ArrayLike, target_bins: ArrayLike, valid: ArrayLike) -> jax.Array:
    """Mean cross-entropy of softmax(logits) against a two-hot label at fractional bin `target`.

    Args:
      logits: (..., h, w, D) unnormalised log-probabilities over D disparity bins.
      target_bins: (..., h, w) the true disparity in bins (fractional, >= 0).
      valid: (..., h, w) pixels scored; those with target outside [0, D - 1] are dropped.
    """
    logits = jnp.asarray(logits)
    bins = logits.shape[-1]
    target = jnp.asarray(target_bins)
    usable = jnp.asarray(valid).astype(bool) & (target >= 0) & (target <= bins - 1)
    target = jnp.clip(target, 0.0, bins - 1.0)
    low = jnp.clip(jnp.floor(target), 0, bins - 2).astype(jnp.int32)
    upper_weight = target - low
    log_p = jax.nn.log_softmax(logits, axis=-1)
    log_low = jnp.take_along_axis(log_p, low[..., None], axis=-1)[..., 0]
    log_high = jnp.take_along_axis(log_p, (low + 1)[..., None], axis=-1)[..., 0]
    nll = -((1.0 - upper_weight) * log_low + upper_weight * log_high)
    return losses.masked_mean(nll, usable)


def coarse_target(disparity_gt: ArrayLike, valid: ArrayLike, factor: int, shape) -> tuple:
    """(disparity in coarse bins, validity) at 1/`factor`: the sample nearest each coarse
    pixel's centre, cropped or zero-padded to `shape` (h, w)."""
    offset = factor // 2
    disparity = jnp.asarray(disparity_gt)[..., offset::factor, offset::factor] / factor
    valid = jnp.asarray(valid)[..., offset::factor, offset::factor]
    height, width = shape
    pad = [(0, 0)] * (disparity.ndim - 2) + [(0, height - disparity.shape[-2]),
                                              (0, width - disparity.shape[-1])]
    return jnp.pad(disparity, pad), jnp.pad(valid, pad)


def out_of_view(disparity_gt: ArrayLike) -> jax.Array:
    """(..., H, W) True where the match x - d_gt (px) lies left of the right image's first
    column, so the right view does not show the point at all."""
    disparity = jnp.asarray(disparity_gt)
    columns = jnp.arange(disparity.shape[-1], dtype=disparity.dtype)
    return columns - disparity < 0


def occluded(disparity_gt: ArrayLike, valid: ArrayLike | None = None, *,
             tolerance: float = 1.0) -> jax.Array:
    """(..., H, W) True where the match x - d_gt is in the right view but hidden there behind a
    surface nearer by more than `tolerance` px of disparity: `drjax.pixel_regions`' occluded
    region (the valid left pixels forward-warped to the right with a z-buffer, each splatted to
    the two columns around x - d), in JAX so that a jitted loss can weigh it.

    Args:
      disparity_gt: (..., H, W) true left-view disparity, px.
      valid: (..., H, W) pixels with ground truth (None: all finite disparities > 0). Invalid
        pixels neither occlude nor are occluded.
    """
    disparity = jnp.asarray(disparity_gt)
    lead, (height, width) = disparity.shape[:-2], disparity.shape[-2:]
    usable = jnp.isfinite(disparity) & (disparity > 0)
    if valid is not None:
        usable = usable & jnp.asarray(valid).astype(bool)
    disparity = jnp.where(usable, disparity, 0.0).reshape((-1, height, width))
    usable = usable.reshape(disparity.shape)
    target = jnp.arange(width, dtype=disparity.dtype) - disparity
    in_view = usable & (target >= 0)
    images = jnp.arange(disparity.shape[0])[:, None, None]
    rows = jnp.arange(height)[None, :, None]
    seen = jnp.full(disparity.shape, -jnp.inf, disparity.dtype)
    for column in (jnp.floor(target), jnp.ceil(target)):
        inside = in_view & (column <= width - 1)
        # Pixels that splat nowhere are sent out of range, where mode="drop" discards them.
        column = jnp.where(inside, column, width).astype(jnp.int32)
        seen = seen.at[images, rows, column].max(disparity, mode="drop")
    nearest = jnp.clip(jnp.rint(target), 0, width - 1).astype(jnp.int32)
    nearest_seen = jnp.take_along_axis(seen, nearest, axis=-1)
    hidden = in_view & (nearest_seen > disparity + tolerance)
    return hidden.reshape(lead + (height, width))


def reduce_loss(values: ArrayLike, weights: ArrayLike, reduction: str = "pixel") -> jax.Array:
    """Weighted mean of per-pixel `values` (B, H, W) over `weights` (B, H, W, >= 0).

    "pixel": every weighted pixel of the batch counts the same. "image": each image's weighted
    mean counts the same (the evaluation's per-image means), over the images with any weight.
    """
    if reduction not in LOSS_REDUCTIONS:
        raise ValueError(f"reduction must be one of {LOSS_REDUCTIONS}, got {reduction!r}")
    if reduction == "pixel":
        return losses.masked_mean(values, weights)
    per_image = losses.masked_mean(values, weights, axis=(-2, -1))
    scored = (jnp.sum(jnp.asarray(weights), axis=(-2, -1)) > 0).astype(per_image.dtype)
    return jnp.sum(per_image * scored) / jnp.maximum(jnp.sum(scored), 1.0)


def stereo_loss(outputs, batch, mask, *, loss_type: str = "disparity", ce_weight: float = 0.1,
                downsample: int = 4, out_of_view_weight: float = 1.0,
                occluded_weight: float = 1.0, reduction: str = "pixel") -> jax.Array:
    """The backbone's training loss on a batch (B, H, W).

    Args:
      outputs: DrStereo outputs: "disparity" (B, H, W) px, "cost_logits" (B, h, w, D).
      batch: "disparity_gt" (B, H, W) px, "depth_gt" (B, H, W) m, "focal" (B,) px,
        "baseline" (B,) m, "doffs" (B,) px.
      mask: (B, H, W) pixels scored.
      loss_type: "disparity" (smooth L1 in px) or "depth" (smooth L1 in metres on f b / d).
      ce_weight: weight of the two-hot cross-entropy at 1/`downsample`.
      out_of_view_weight: weight of the main term on pixels whose match is out of the right
        view (`out_of_view`), against 1 on the others; the term stays a weighted mean.
      occluded_weight: the same for pixels whose match is hidden in the right view
        (`occluded`, computed from `batch["valid"]` when present).
      reduction: how the main term averages its pixels (`reduce_loss`: "pixel" or "image").
    """
    if loss_type not in LOSS_TYPES:
        raise ValueError(f"loss_type must be one of {LOSS_TYPES}, got {loss_type!r}")
    disparity = outputs["disparity"]
    weights = mask * jnp.where(out_of_view(batch["disparity_gt"]), out_of_view_weight, 1.0)
    if occluded_weight != 1.0:
        hidden = occluded(batch["disparity_gt"], batch.get("valid"))
        weights = weights * jnp.where(hidden, occluded_weight, 1.0)
    if loss_type == "disparity":
        main = reduce_loss(smooth_l1(disparity - batch["disparity_gt"]), weights, reduction)
    else:
        per_image = lambda v: jnp.reshape(v, (-1, 1, 1))  # noqa: E731
        focal_baseline = per_image(batch["focal"]) * per_image(batch["baseline"])
        shifted = jnp.maximum(disparity + per_image(batch["doffs"]), 0.05)
        main = reduce_loss(smooth_l1(focal_baseline / shifted - batch["depth_gt"]), weights,
                           reduction)
    logits = outputs["cost_logits"]
    target, target_valid = coarse_target(batch["disparity_gt"], mask, downsample,
                                         logits.shape[-3:-1])
    return main + ce_weight * two_hot_cross_entropy(logits, target, target_valid)


def _blur3(image: jax.Array) -> jax.Array:
    """Separable [1, 2, 1] / 4 blur of (B, H, W, C) images, edges replicated."""
    padded = jnp.pad(image, ((0, 0), (1, 1), (1, 1), (0, 0)), mode="edge")
    rows = 0.25 * padded[:, :-2] + 0.5 * padded[:, 1:-1] + 0.25 * padded[:, 2:]
    return 0.25 * rows[:, :, :-2] + 0.5 * rows[:, :, 1:-1] + 0.25 * rows[:, :, 2:]


def photometric_augment(key: jax.Array, left: ArrayLike, right: ArrayLike, *,
                        strength: float = 1.0) -> tuple[jax.Array, jax.Array]:
    """Random gain, colour balance, gamma, blur and noise for a batch of pairs (pure).

    Each image of each view draws its own values, so the two views also differ photometrically
    (as real cameras do); geometry is untouched, so disparity labels stay exact.

    Args:
      key: a JAX PRNG key.
      left, right: (B, H, W, 3) images in [0, 1].
      strength: 0 = no change; 1 = gain 0.7-1.3, colour +-10 %, gamma 0.75-1.33, blur mix up to
        100 %, noise sigma up to 0.03.

    Returns:
      (left, right) augmented, clipped to [0, 1].
    """
    views = jnp.stack([jnp.asarray(left), jnp.asarray(right)])  # (2, B, H, W, 3)
    lead = views.shape[:2]
    keys = jax.random.split(key, 5)
    s = float(strength)
    gain = 1.0 + s * jax.random.uniform(keys[0], lead + (1, 1, 1), minval=-0.3, maxval=0.3)
    colour = 1.0 + s * jax.random.uniform(keys[1], lead + (1, 1, 3), minval=-0.1, maxval=0.1)
    log_gamma = s * jax.random.uniform(keys[2], lead + (1, 1, 1), minval=-0.29, maxval=0.29)
    blur_mix = s * jax.random.uniform(keys[3], lead + (1, 1, 1))
    noise_sigma = s * 0.03 * jax.random.uniform(keys[4], lead + (1, 1, 1))
    noise = jax.random.normal(jax.random.fold_in(key, 7), views.shape, views.dtype)

    out = jnp.clip(views, 0.0, 1.0) ** jnp.exp(log_gamma)
    flat = out.reshape((-1,) + out.shape[2:])
    blurred = _blur3(flat).reshape(out.shape)
    out = (1.0 - blur_mix) * out + blur_mix * blurred
    out = out * gain * colour + noise_sigma * noise
    out = jnp.clip(out, 0.0, 1.0)
    return out[0], out[1]
