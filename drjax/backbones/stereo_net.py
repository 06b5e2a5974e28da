"""DrStereo: drjax's learned stereo backbone, a small 2D-convolution network in Flax.

Why this architecture (the fast end of the field, measured for XLA's CPU backend):
- Shared features down to 1/4 resolution, then a correlation volume at 1/4 with the disparities
  as channels (LightStereo's idea): a 192 px search is 48 channels of a 2D feature map, so the
  cost aggregation is a 2D hourglass. 3D convolutions (PSMNet, GwcNet) and the full-resolution
  recurrent updates of RAFT-Stereo are several times slower per pixel on CPU, where XLA's 2D
  convolutions and dots are the only well-optimised kernels.
- Soft-argmin over the aggregated cost gives a sub-pixel disparity at 1/4; a cross-entropy term
  on the same distribution (see `drjax.backbones.stereo_loss`) keeps it unimodal: soft-argmin
  regression alone collapses to a constant disparity within a few hundred steps.
- RAFT's convex upsampling (each full-resolution pixel a learned convex mix of its 3x3 coarse
  neighbours) brings the disparity to full resolution without blurring object edges the way
  bilinear upsampling does.
- A light residual refinement at 1/2 resolution guided by the left image (StereoNet's
  edge-aware refinement) sharpens depth discontinuities, where learned backbones err most.
- Optionally a context refinement after it (`context_refine`): a small U-Net at 1/2 down to
  1/16 that sees the disparity, the left image and features, how well the right image warped
  by that disparity matches the left one, and how far each pixel's match lies inside the right
  image. Pixels whose match is out of view or occluded cannot be matched, only guessed from
  their surroundings, and the dilated refinement sees too little around them to guess from
  (its receptive field spans about 40 px; the U-Net's about 250 px).
- Optionally a full-resolution edge refinement last (`edge_refine`, EdgeRefinement), guided by
  the left image and the photometric error of the right image warped by the disparity.

Inputs are rectified pairs of any size: the network pads to a multiple of 32 inside and crops
its output back. Disparity is in pixels of the input, left view, >= 0.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from drjax.backbones.fill import MIN_DISPARITY
from drjax.models.layers import Upsample2x
from drjax.warp import warp_right_to_left

# Input sizes are padded to a multiple of this (the hourglass reaches 1/32 of the input).
SIZE_MULTIPLE = 32
# The smallest input side (pixels): below it the coarsest level has no interior.
MIN_SIZE = 32
DOWNSAMPLE = 4  # the cost volume's resolution, 1/DOWNSAMPLE of the input


class ConvBN(nn.Module):
    """3x3 (or `kernel`) convolution, optional stride, then ReLU (no batch statistics: the
    network trains on small batches of crops, and inference must not depend on the batch)."""

    features: int
    stride: int = 1
    kernel: int = 3
    relu: bool = True

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        x = nn.Conv(self.features, (self.kernel, self.kernel), strides=self.stride,
                    padding="SAME")(x)
        return nn.relu(x) if self.relu else x


class ResBlock(nn.Module):
    features: int
    stride: int = 1

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        y = ConvBN(self.features, self.stride)(x)
        y = ConvBN(self.features, relu=False)(y)
        if self.stride != 1 or x.shape[-1] != self.features:
            x = nn.Conv(self.features, (1, 1), strides=self.stride)(x)
        return nn.relu(x + y)


class FeatureNet(nn.Module):
    """(B, H, W, 3) in [0, 1] -> ((B, H/2, W/2, C2), (B, H/4, W/4, C4))."""

    widths: tuple[int, int] = (32, 64)

    @nn.compact
    def __call__(self, image: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = (image - 0.5) / 0.25
        half = ResBlock(self.widths[0])(ConvBN(self.widths[0], stride=2)(x))
        quarter = ResBlock(self.widths[1], stride=2)(half)
        quarter = ResBlock(self.widths[1])(quarter)
        return half, quarter


def correlation_volume(left_features: jax.Array, right_features: jax.Array,
                       num_disparities: int) -> jax.Array:
    """Cosine correlation of left features with right features shifted by 0..D-1 pixels.

    Args:
      left_features, right_features: (B, h, w, C) feature maps of the two views.
      num_disparities: D, the number of integer shifts (pixels at this resolution).

    Returns:
      (B, h, w, D): channel d is the cosine similarity of left pixel x with right pixel x - d;
      0 where x - d falls outside the image.
    """
    def normalise(f):
        return f * jax.lax.rsqrt(jnp.sum(f * f, axis=-1, keepdims=True) + 1e-6)

    left, right = normalise(left_features), normalise(right_features)
    width = left.shape[2]
    channels = []
    for d in range(num_disparities):
        if d == 0:
            shifted = right
        elif d >= width:
            shifted = jnp.zeros_like(right)
        else:
            shifted = jnp.pad(right[:, :, : width - d], ((0, 0), (0, 0), (d, 0), (0, 0)))
        channels.append(jnp.sum(left * shifted, axis=-1))
    return jnp.stack(channels, axis=-1)


def in_view_bins(correlation: jax.Array) -> jax.Array:
    """(B, h, w, D) -> (B, h, w, D) float: 1 where bin d's match x - d lies inside the image."""
    width, bins = correlation.shape[2], correlation.shape[3]
    inside = jnp.arange(width)[:, None] >= jnp.arange(bins)[None, :]
    return jnp.broadcast_to(inside.astype(correlation.dtype), correlation.shape)


def backbone_output(disparity: jax.Array, max_disparity: float) -> tuple[jax.Array, jax.Array]:
    """DrStereo's disparity as the Backbone protocol wants it (pure; works with symbolic shapes).

    Args:
      disparity: (..., H, W) network disparity, pixels.
      max_disparity: the network's search range, pixels.

    Returns:
      (disparity clamped to >= MIN_DISPARITY px so depth is finite everywhere, valid bool
      (..., H, W): the match x - d lies inside the right image and d < max_disparity).
    """
    columns = jax.lax.broadcasted_iota(disparity.dtype, disparity.shape, disparity.ndim - 1)
    valid = (columns - disparity >= 0) & (disparity < max_disparity)
    return jnp.maximum(disparity, MIN_DISPARITY), valid


def soft_argmin(logits: jax.Array, window: int = 0, threshold: float = 0.0) -> jax.Array:
    """Expected disparity index under softmax(logits) over the last axis: (..., D) -> (...).

    With `window` > 0 the expectation is taken over the bins within `window` of the most
    likely bin only (renormalised): where the distribution has two modes, e.g. a foreground
    and a background at an edge, or a visible and a guessed surface, the full expectation
    lands between them, on neither surface, and that is a gross error; the mode's
    neighbourhood keeps the sub-pixel estimate of the likelier one. With `threshold` > 0
    (bins) the windowed estimate replaces the full one only where they differ by more than
    that: a unimodal distribution keeps the full expectation its weights were trained to give
    (its far tail, cut by the window, shifts it by a fraction of a bin, which matters most for
    the smallest disparities, the far range). 0 and 0 is the plain soft-argmin.
    """
    if window < 0 or threshold < 0:
        raise ValueError(f"window and threshold must be >= 0 bins, got {window} and {threshold}")
    bins = jnp.arange(logits.shape[-1], dtype=logits.dtype)
    full = jnp.sum(jax.nn.softmax(logits, axis=-1) * bins, axis=-1)
    if not window:
        return full
    mode = jnp.argmax(logits, axis=-1)[..., None].astype(logits.dtype)
    near_mode = jnp.where(jnp.abs(bins - mode) <= window, logits, -jnp.inf)
    windowed = jnp.sum(jax.nn.softmax(near_mode, axis=-1) * bins, axis=-1)
    return jnp.where(jnp.abs(windowed - full) > threshold, windowed, full)


def convex_upsample(disparity: jax.Array, mask_logits: jax.Array, factor: int) -> jax.Array:
    """RAFT's convex upsampling of a coarse map: (B, h, w) and (B, h, w, 9 f^2) -> (B, f h, f w).

    Each fine pixel is a convex combination (softmax over 9) of its coarse 3x3 neighbourhood;
    values are multiplied by `factor` (a disparity in coarse pixels becomes fine pixels).
    """
    batch, height, width = disparity.shape
    padded = jnp.pad(disparity * factor, ((0, 0), (1, 1), (1, 1)), mode="edge")
    neighbours = jnp.stack(
        [padded[:, i:i + height, j:j + width] for i in range(3) for j in range(3)], axis=-1)
    weights = jax.nn.softmax(mask_logits.reshape(batch, height, width, factor, factor, 9), -1)
    fine = jnp.sum(weights * neighbours[:, :, :, None, None, :], axis=-1)  # (B, h, w, f, f)
    return jnp.transpose(fine, (0, 1, 3, 2, 4)).reshape(batch, height * factor, width * factor)


def hourglass(level0: jax.Array, widths) -> jax.Array:
    """Encoder-decoder from (B, h, w, widths[0]) down to 1/8 of it and back, skips added.

    A plain function, not a module: the blocks it makes belong to the calling module, named in
    the order made, so weights saved before it was factored out still load.
    """
    w0, w1, w2, w3 = widths
    level1 = ResBlock(w1)(ResBlock(w1, stride=2)(level0))
    level2 = ResBlock(w2)(ResBlock(w2, stride=2)(level1))
    level3 = ResBlock(w3)(ResBlock(w3, stride=2)(level2))
    up2 = ResBlock(w2)(nn.relu(Upsample2x(w2)(level3)) + level2)
    up1 = ResBlock(w1)(nn.relu(Upsample2x(w1)(up2)) + level1)
    return ResBlock(w0)(nn.relu(Upsample2x(w0)(up1)) + level0)


def _half(x: jax.Array) -> jax.Array:
    """2x2 mean pooling of (B, H, W, ...) maps, H and W even."""
    batch, height, width = x.shape[:3]
    return x.reshape(batch, height // 2, 2, width // 2, 2, *x.shape[3:]).mean(axis=(2, 4))


class ContextRefinement(nn.Module):
    """A residual disparity (B, H, W) px from what the matching could not settle.

    Inputs at 1/2 resolution: the disparity, the left image and its 1/2 features, the absolute
    difference of the left image and the right image warped by the disparity (large where the
    match is wrong or occluded), and the signed distance (x - d) of each match from the right
    image's left edge (negative: out of view). A U-Net of `widths` from 1/2 to 1/16 turns them
    into a residual whose last layer starts at zero, so weights trained without this module
    start from exactly their own output.
    """

    widths: tuple[int, int, int, int] = (16, 24, 32, 48)

    @nn.compact
    def __call__(self, disparity, left, right, left_half):
        batch, height, width = disparity.shape
        guide = jax.lax.stop_gradient(disparity)  # an input here, not a path for its gradient
        warped, _ = warp_right_to_left(right, guide)
        columns = jnp.arange(width, dtype=guide.dtype)
        margin = jnp.clip((columns - guide) / 64.0, -2.0, 2.0)
        full = jnp.concatenate([jnp.abs(left - warped), margin[..., None]], axis=-1)
        x = jnp.concatenate([_half(guide)[..., None] / 64.0, _half(left) - 0.5, _half(full),
                             left_half], axis=-1)
        level0 = ResBlock(self.widths[0])(ConvBN(self.widths[0])(x))
        up0 = hourglass(level0, self.widths)
        residual = nn.Conv(1, (3, 3), padding="SAME", kernel_init=nn.initializers.zeros)(up0)
        residual = jax.image.resize(residual[..., 0], (batch, height, width), "linear")
        return 2.0 * residual


class EdgeRefinement(nn.Module):
    """A residual disparity (B, H, W) px at full resolution, where the edges are.

    The other stages end at 1/4 or 1/2 resolution and are upsampled, so a depth discontinuity
    can land a pixel or two off, and a pixel there that takes the wrong side is off by the
    whole jump. This stage sees the disparity, the left image and how badly the right image
    warped by that disparity matches it (cascade residual learning's cue: the error is large
    exactly where the disparity is wrong) at full resolution, through dilated 3x3 convolutions
    (receptive field about 35 px). Its last layer starts at zero, so weights trained without it
    start from exactly their own output.
    """

    width: int = 16

    @nn.compact
    def __call__(self, disparity, left, right):
        guide = jax.lax.stop_gradient(disparity)
        warped, _ = warp_right_to_left(right, guide)
        x = jnp.concatenate([disparity[..., None] / 64.0, left - 0.5, jnp.abs(left - warped)],
                            axis=-1)
        x = ConvBN(self.width)(x)
        for dilation in (1, 2, 4, 8, 1):
            y = nn.Conv(self.width, (3, 3), kernel_dilation=dilation, padding="SAME")(x)
            x = nn.relu(x + y)
        residual = nn.Conv(1, (3, 3), padding="SAME", kernel_init=nn.initializers.zeros)(x)
        return 2.0 * residual[..., 0]


class StackedAggregation(nn.Module):
    """A second hourglass at 1/4 over the first one's features and its disparity distribution,
    returning a residual (B, h, w, D) for the cost logits (PSMNet's stacked hourglasses, in 2D).

    Its output layer starts at zero, so weights trained without it start from exactly their
    own output; it adds capacity where the disparity is decided (the 1/4 distribution) rather
    than after it.
    """

    widths: tuple[int, int, int, int] = (48, 64, 96, 128)

    @nn.compact
    def __call__(self, features: jax.Array, logits: jax.Array) -> jax.Array:
        x = jnp.concatenate([features, jax.nn.softmax(logits, axis=-1)], axis=-1)
        level0 = ResBlock(self.widths[0])(x)
        up0 = hourglass(level0, self.widths)
        return nn.Conv(logits.shape[-1], (3, 3), padding="SAME",
                       kernel_init=nn.initializers.zeros)(up0)


# What a config.model key means when a config leaves it out (and every training run saved
# before the key existed does): the value DrStereo had before it defaulted to the shipped
# network, so that a saved config or manifest builds the network it trained.
UNSET_MEANS = {"max_disparity": 192, "feature_widths": (32, 64),
               "hourglass_widths": (64, 96, 128, 160), "refine": True, "refine_width": 16,
               "in_view_channels": False, "context_refine": False,
               "context_widths": (16, 24, 32, 48), "stacked_aggregation": False,
               "edge_refine": False, "edge_refine_width": 16, "mode_window": 0,
               "mode_threshold": 0.0}


class DrStereo(nn.Module):
    """Rectified pair -> left-view disparity (px).

    Attributes:
      max_disparity: the largest disparity searched, pixels of the input (a multiple of 4).
      feature_widths: channels of the 1/2 and 1/4 features.
      hourglass_widths: channels of the aggregation at 1/4, 1/8, 1/16 and 1/32.
      refine: add the 1/2-resolution edge-aware residual refinement.
      refine_width: channels of that refinement.
      in_view_channels: give the aggregation one more channel per disparity bin, 1 where that
        bin's match lies inside the right image: zero-padded correlation alone does not tell
        an unmatchable bin from a poor match, and out-of-view pixels are where it errs most.
      context_refine: add the ContextRefinement U-Net after the edge-aware refinement.
      context_widths: channels of its levels at 1/2, 1/4, 1/8 and 1/16.
      stacked_aggregation: add a second hourglass (StackedAggregation, hourglass_widths) that
        corrects the first one's cost logits.
      edge_refine: add the full-resolution EdgeRefinement last.
      edge_refine_width: channels of that refinement.
      mode_window: soft-argmin over only the bins within this many 1/4-resolution bins of
        the most likely one (`soft_argmin`); 0 is the plain soft-argmin that weights before
        stage 18 were trained with. It has no weights: the same parameters run with any value.
      mode_threshold: with `mode_window`, use the windowed soft-argmin only where it differs
        from the full one by more than this many bins (0: everywhere).
    """

    # The defaults are the shipped network (configs/backbone_synthetic.py, stage 20); the
    # stages before it turn the later additions off (UNSET_MEANS).
    max_disparity: int = 192
    feature_widths: tuple[int, int] = (24, 48)
    hourglass_widths: tuple[int, int, int, int] = (48, 64, 96, 128)
    refine: bool = True
    refine_width: int = 16
    in_view_channels: bool = True
    context_refine: bool = True
    context_widths: tuple[int, int, int, int] = (16, 24, 32, 48)
    stacked_aggregation: bool = True
    edge_refine: bool = True
    edge_refine_width: int = 16
    mode_window: int = 3
    mode_threshold: float = 0.0

    @nn.compact
    def __call__(self, left: jax.Array, right: jax.Array) -> dict[str, jax.Array]:
        """Args:
          left, right: (B, H, W, 3) images scaled to [0, 1], H and W >= MIN_SIZE.

        Returns:
          dict with "disparity" (B, H, W) pixels, "cost_logits" (B, ceil(H/4), ceil(W/4), D/4)
          the disparity distribution at 1/4 (index d means 4 d pixels), and
          "disparity_coarse" (B, ceil(H/4), ceil(W/4)) its soft-argmin in input pixels.
        """
        if self.max_disparity % DOWNSAMPLE or self.max_disparity <= 0:
            raise ValueError(f"max_disparity must be a positive multiple of {DOWNSAMPLE}, got "
                             f"{self.max_disparity}")
        height, width = left.shape[1:3]
        if height < MIN_SIZE or width < MIN_SIZE:
            raise ValueError(f"DrStereo needs images of at least {MIN_SIZE}x{MIN_SIZE} pixels, "
                             f"got {height}x{width}")
        pad_h = SIZE_MULTIPLE * -(-height // SIZE_MULTIPLE) - height
        pad_w = SIZE_MULTIPLE * -(-width // SIZE_MULTIPLE) - width
        pad = ((0, 0), (0, pad_h), (0, pad_w), (0, 0))
        left_p, right_p = jnp.pad(left, pad, mode="edge"), jnp.pad(right, pad, mode="edge")

        features = FeatureNet(self.feature_widths)
        both_half, both_quarter = features(jnp.concatenate([left_p, right_p], axis=0))
        batch = left.shape[0]
        left_half, left_quarter = both_half[:batch], both_quarter[:batch]
        # Matching features without a final ReLU: all-positive features make every cosine
        # similarity close to 1, a flat cost volume that soft-argmin cannot recover from.
        matching = nn.Conv(self.feature_widths[1], (1, 1), name="matching")(both_quarter)
        bins = self.max_disparity // DOWNSAMPLE
        correlation = correlation_volume(matching[:batch], matching[batch:], bins)

        w0 = self.hourglass_widths[0]
        context = ConvBN(w0 // 2, kernel=1)(left_quarter)
        inputs = [correlation, context]
        if self.in_view_channels:
            inputs.append(in_view_bins(correlation))
        level0 = ResBlock(w0)(jnp.concatenate(inputs, axis=-1))
        up0 = hourglass(level0, self.hourglass_widths)
        # The correlation passes straight through, so the network starts from plain matching.
        logits = nn.Conv(bins, (3, 3), padding="SAME")(up0) + 10.0 * correlation
        if self.stacked_aggregation:
            logits = logits + StackedAggregation(self.hourglass_widths, name="stacked")(up0,
                                                                                       logits)
        # 1/4-resolution pixels
        coarse = soft_argmin(logits, self.mode_window, self.mode_threshold)

        mask = ConvBN(w0)(up0)
        mask = 0.25 * nn.Conv(9 * DOWNSAMPLE * DOWNSAMPLE, (1, 1))(mask)
        disparity = convex_upsample(coarse, mask, DOWNSAMPLE)

        if self.refine:
            disparity = disparity + self._refinement(disparity, left_p, left_half)
        if self.context_refine:
            disparity = disparity + ContextRefinement(self.context_widths, name="context")(
                disparity, left_p, right_p, left_half)
        if self.edge_refine:
            disparity = disparity + EdgeRefinement(self.edge_refine_width, name="edge")(
                disparity, left_p, right_p)
        disparity = jnp.maximum(disparity, 0.0)
        return {
            "disparity": disparity[:, :height, :width],
            "cost_logits": logits[:, : -(-height // DOWNSAMPLE), : -(-width // DOWNSAMPLE)],
            "disparity_coarse": DOWNSAMPLE * coarse[:, : -(-height // DOWNSAMPLE),
                                                    : -(-width // DOWNSAMPLE)],
        }

    def _refinement(self, disparity, left, left_half):
        """A residual (B, H, W) in pixels from the disparity and the left image at 1/2."""
        batch, height, width = disparity.shape
        half = _half(disparity) / 2
        image = _half(left)
        x = jnp.concatenate([half[..., None] / 32.0, image - 0.5, left_half], axis=-1)
        x = ConvBN(self.refine_width)(x)
        for dilation in (1, 2, 4, 1):
            y = nn.Conv(self.refine_width, (3, 3), kernel_dilation=dilation, padding="SAME")(x)
            x = nn.relu(x + y)
        residual = nn.Conv(1, (3, 3), padding="SAME", kernel_init=nn.initializers.zeros)(x)
        residual = jax.image.resize(residual[..., 0], (batch, height, width), "linear")
        return 2.0 * residual
