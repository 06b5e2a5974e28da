"""The DR network end to end: backbone disparity and images in, refined depth out.

Input normalisation (why it looks like this): a model trained on one camera must not break on
another. Under a change of focal * baseline by a factor k the same scene keeps its disparities and
images while every depth scales by k. So the network never sees metres: it sees
- log depth minus its per-image mean over valid pixels (invariant to k),
- disparity divided by a fixed pixel scale (the backbone's error is a disparity error, and the
  relative depth error eps_d / d depends on disparity alone),
- the left image and the right image warped by the backbone disparity, centred at 0,
and predicts a unitless multiplicative residual, so refined depth = Z_a (1 + f) scales by k
exactly. The additive ablation ("additive") predicts metres, rescaled by the per-image depth
scale so that it too is calibration-equivariant; "additive_naive" is the paper's additive
ablation as written, Z = Z_a + f with f in metres straight from the U-Net.

Extensions beyond the paper (all off by default, so the defaults are the paper's network):
- `extra_inputs`: e.g. "backbone_valid" tells the network which pixels the backbone matched;
  without it the network cannot tell good pixels (leave alone) from filled ones (fix).
- `max_input_depth`: clamps Z_a at a depth in metres before anything else. Near-zero backbone
  disparities give absurd depths that carry much of the error; the clamp is the one piece that
  is in metres and so trades exact calibration-equivariance for that gain (None = off).
- `gate_residual`: a second output channel g and residual = f * sigmoid(g), so the network can
  learn to switch its correction off where the backbone is right.
- `residual_activation="expm1"`: the U-Net predicts the log ratio g = log(Z / Z_a) and
  f = exp(g) - 1, so Z = Z_a + f Z_a is still the paper's rule, trained with the paper's loss. Why:
  the backbone's worst pixels are fattened foreground edges where Z / Z_a reaches 10 and more;
  there g is a difference of two nearby log depths (an input channel), which convolutions
  produce easily, while f itself would have to be an exponential of it. Depth also stays > 0.
  On synthetic + SGBM at CPU budgets it measured no better than "linear" (docs/RELATIVE_LOSS.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from drjax import geometry, losses, warp
from drjax.models.unet import UNet

EXTRA_INPUTS = ("disparity", "warp_valid", "photometric_error", "backbone_valid")
RESIDUAL_ACTIVATIONS = ("linear", "expm1")
# |log(Z / Z_a)| at most this (a factor of ~150): exp stays finite whatever the network outputs.
MAX_LOG_RATIO = 5.0


def _per_image_mean(values: jax.Array, valid: jax.Array) -> jax.Array:
    return losses.masked_mean(values, valid, axis=(-2, -1))[..., None, None]


# Refined depth is kept >= this fraction of the backbone's depth (metres / metres).
MIN_DEPTH_RATIO = 0.05


class DepthRefiner(nn.Module):
    """Refines backbone depth. All array inputs are batched.

    Attributes:
      features: channel widths of the U-Net levels.
      mode: "multiplicative" (paper), "additive" (ablation, f rescaled per image) or
        "additive_naive" (the paper's ablation: f in metres, no rescaling).
      extra_inputs: inputs beyond the paper's (Z_a, I_l, I_r^l), any of EXTRA_INPUTS.
      disparity_scale: pixels that map the disparity input to about 1.
      normalization: U-Net normalisation ("none", "group", "layer").
      max_input_depth: metres at which Z_a is clamped before refinement; None = no clamp.
      gate_residual: multiply the residual by a learned per-pixel gate in (0, 1).
      residual_activation: "linear" (paper: the U-Net outputs f) or "expm1" (it outputs
        log(Z / Z_a), f = exp(.) - 1; multiplicative mode only).
    """

    features: Sequence[int] = (32, 64, 128, 256)
    mode: str = "multiplicative"
    extra_inputs: Sequence[str] = ()
    disparity_scale: float = 64.0
    normalization: str = "none"
    max_input_depth: float | None = None
    gate_residual: bool = False
    residual_activation: str = "linear"

    @nn.compact
    def __call__(
        self,
        left: jax.Array,
        right: jax.Array,
        disparity_backbone: jax.Array,
        focal: jax.Array,
        baseline: jax.Array,
        doffs: jax.Array | float = 0.0,
        backbone_valid: jax.Array | None = None,
    ) -> dict[str, jax.Array]:
        """Args:
          left, right: (B, H, W, 3) images scaled to [0, 1].
          disparity_backbone: (B, H, W) backbone disparity, pixels (> 0 where usable).
          focal: (B,) focal length, px. baseline: (B,) metres. doffs: (B,) or scalar, px.
          backbone_valid: (B, H, W) 1 where the backbone trusted its match (needed only when
            "backbone_valid" is in extra_inputs).

        Returns:
          dict with "depth" (B, H, W) refined depth in metres (>= MIN_DEPTH_RATIO times the
          backbone's), "residual" (B, H, W) the network output f, "depth_backbone" (B, H, W)
          Z_a in metres.
        """
        if self.residual_activation not in RESIDUAL_ACTIVATIONS:
            raise ValueError(f"residual_activation must be one of {RESIDUAL_ACTIVATIONS}, got "
                             f"{self.residual_activation!r}")
        if self.residual_activation == "expm1" and self.mode != "multiplicative":
            raise ValueError("residual_activation='expm1' needs mode='multiplicative'")
        unknown = set(self.extra_inputs) - set(EXTRA_INPUTS)
        if unknown:
            raise ValueError(f"unknown extra_inputs {sorted(unknown)}; choose from {EXTRA_INPUTS}")
        per_image = lambda v: jnp.asarray(v, jnp.float32).reshape(-1, 1, 1)  # noqa: E731
        depth_backbone = geometry.disparity_to_depth(
            disparity_backbone, focal=per_image(focal), baseline=per_image(baseline),
            doffs=per_image(doffs),
        )
        if self.max_input_depth is not None:
            depth_backbone = jnp.minimum(depth_backbone, self.max_input_depth)
        usable = depth_backbone > 0
        log_depth = jnp.log(jnp.where(usable, depth_backbone, 1.0))
        log_centre = _per_image_mean(log_depth, usable)
        warped, warp_valid = warp.warp_right_to_left(right, disparity_backbone)

        channels = [
            left - 0.5,
            warped - 0.5,
            jnp.where(usable, log_depth - log_centre, 0.0)[..., None],
        ]
        if "disparity" in self.extra_inputs:
            channels.append((disparity_backbone / self.disparity_scale)[..., None])
        if "warp_valid" in self.extra_inputs:
            channels.append(warp_valid[..., None])
        if "photometric_error" in self.extra_inputs:
            channels.append(jnp.mean(jnp.abs(left - warped), axis=-1, keepdims=True))
        if "backbone_valid" in self.extra_inputs:
            if backbone_valid is None:
                raise ValueError("extra input 'backbone_valid' needs the backbone_valid array")
            channels.append(jnp.asarray(backbone_valid, jnp.float32)[..., None])
        x = jnp.concatenate(channels, axis=-1)

        height, width = x.shape[1:3]
        multiple = 2 ** (len(self.features) - 1)
        # Ceil-division form: jax.export can pad a symbolic size this way, not with `%`.
        pad_h = multiple * -(-height // multiple) - height
        pad_w = multiple * -(-width // multiple) - width
        x = jnp.pad(x, ((0, 0), (0, pad_h), (0, pad_w), (0, 0)), mode="edge")
        head = UNet(self.features, 2 if self.gate_residual else 1, self.normalization)(x)
        head = head[:, :height, :width]
        out = head[..., 0]
        if self.gate_residual:
            # Zero-initialised head: gate 0.5 times residual 0, still the identity at init.
            out = out * nn.sigmoid(head[..., 1])
        if self.residual_activation == "expm1":
            out = jnp.expm1(MAX_LOG_RATIO * jnp.tanh(out / MAX_LOG_RATIO))

        if self.mode == "additive":
            # Metres, in units of the image's typical depth, so calibration scales it too.
            out = out * jnp.exp(log_centre)
        residual = jnp.where(usable, out, 0.0)
        depth = losses.refine_depth(depth_backbone, residual, mode=self.mode)
        # A linear residual can reach f <= -1: depth at or behind the camera. The loss trains
        # the residual, so this floor changes no gradient, only what the depth output says.
        depth = jnp.maximum(depth, MIN_DEPTH_RATIO * depth_backbone)
        return {"depth": depth, "residual": residual, "depth_backbone": depth_backbone}
