"""The U-Net of the DR network (paper Sec. 3.3). It maps features to a residual; no losses here.

Flax linen, not nnx: the train step is a pure function of (params, batch), which is what
`jax.jit` with shardings, Orbax's StandardSave and `jax.export` all consume directly.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from drjax.models.layers import Upsample2x, max_pool_2x2

NORMALIZATIONS = ("none", "group", "layer")


class ConvBlock(nn.Module):
    """Two 3x3 convolutions, each followed by optional normalisation and ReLU."""

    features: int
    normalization: str = "none"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for _ in range(2):
            x = nn.Conv(self.features, (3, 3), padding="SAME")(x)
            if self.normalization == "group":
                x = nn.GroupNorm(num_groups=min(8, self.features))(x)
            elif self.normalization == "layer":
                x = nn.LayerNorm()(x)
            x = nn.relu(x)
        return x


class UNet(nn.Module):
    """Encoder-decoder with skip connections: (B, H, W, Cin) -> (B, H, W, out_features).

    H and W must be divisible by 2 ** (len(features) - 1). The output layer is zero-initialised,
    so an untrained network outputs 0 (the identity refinement).
    """

    features: Sequence[int] = (32, 64, 128, 256)
    out_features: int = 1
    normalization: str = "none"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        if self.normalization not in NORMALIZATIONS:
            raise ValueError(f"normalization must be one of {NORMALIZATIONS}")
        skips = []
        for width in self.features[:-1]:
            x = ConvBlock(width, self.normalization)(x)
            skips.append(x)
            x = max_pool_2x2(x)
        x = ConvBlock(self.features[-1], self.normalization)(x)
        for width, skip in zip(reversed(self.features[:-1]), reversed(skips), strict=True):
            x = Upsample2x(width)(x)
            x = jnp.concatenate([x, skip], axis=-1)
            x = ConvBlock(width, self.normalization)(x)
        return nn.Conv(
            self.out_features,
            (1, 1),
            kernel_init=nn.initializers.zeros,
            bias_init=nn.initializers.zeros,
            name="residual_head",
        )(x)
