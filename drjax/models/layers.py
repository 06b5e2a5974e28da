"""U-Net building blocks written so that XLA's CPU backend runs them fast.

Both are exact reformulations (same math, same parameter shapes as the usual layers):
- `Upsample2x` is a 2x2, stride-2 transposed convolution computed as one per-pixel matmul
  (Cin -> 4*Cout) followed by depth-to-space; XLA lowers the transposed conv's weight gradient
  to a slow dilated convolution, the matmul form to a dot.
- `max_pool_2x2` is a reshape and max.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


class Upsample2x(nn.Module):
    """Transposed convolution, kernel 2x2, stride 2: (B, H, W, Cin) -> (B, 2H, 2W, features)."""

    features: int
    kernel_init: nn.initializers.Initializer = nn.initializers.lecun_normal()

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        batch, height, width, channels = x.shape
        kernel = self.param("kernel", self.kernel_init, (2, 2, channels, self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        # (Cin, 2, 2, Cout) flattened so one dot produces all four output sub-pixels.
        flat = jnp.transpose(kernel, (2, 0, 1, 3)).reshape(channels, 4 * self.features)
        y = jnp.dot(x.reshape(-1, channels), flat.astype(x.dtype))
        y = y.reshape(batch, height, width, 2, 2, self.features)
        y = jnp.transpose(y, (0, 1, 3, 2, 4, 5)).reshape(batch, 2 * height, 2 * width, self.features)
        return y + bias.astype(x.dtype)


def max_pool_2x2(x: jax.Array) -> jax.Array:
    """2x2 max pooling, stride 2: (B, H, W, C) -> (B, H/2, W/2, C); H and W must be even."""
    batch, height, width, channels = x.shape
    return x.reshape(batch, height // 2, 2, width // 2, 2, channels).max(axis=(2, 4))
