"""U-Net building blocks written so that XLA's CPU backend runs them fast.

Both are exact reformulations (same math, same parameter shapes as the usual layers):
- `Upsample2x` is a 2x2, stride-2 transposed convolution computed as one per-pixel matmul
  (Cin -> 4*Cout) followed by depth-to-space; XLA lowers the transposed conv's weight gradient
  to a slow dilated convolution, the matmul form to a dot.
- `max_pool_2x2` is a reshape and max, with a backward pass that sends the gradient to the
  first maximum of each window, exactly as XLA's select-and-scatter for `nn.max_pool`.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp


class Upsample2x(nn.Module):
    """Transposed convolution, kernel 2x2, stride 2: (B, H, W, Cin) -> (B, 2H, 2W, features).

    Same parameters ("kernel" (2, 2, Cin, features), "bias") and outputs as
    `nn.ConvTranspose(features, (2, 2), strides=(2, 2))`.
    """

    features: int
    kernel_init: nn.initializers.Initializer = nn.initializers.lecun_normal()

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        batch, height, width, channels = x.shape
        kernel = self.param("kernel", self.kernel_init, (2, 2, channels, self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        # nn.ConvTranspose (transpose_kernel=False, SAME) applies the kernel flipped in space;
        # flip it here too so parameters mean the same. Then (Cin, 2, 2, Cout) flattened so one
        # dot produces all four output sub-pixels.
        flipped = kernel[::-1, ::-1]
        flat = jnp.transpose(flipped, (2, 0, 1, 3)).reshape(channels, 4 * self.features)
        y = jnp.dot(x.reshape(-1, channels), flat.astype(x.dtype))
        y = y.reshape(batch, height, width, 2, 2, self.features)
        y = jnp.transpose(y, (0, 1, 3, 2, 4, 5)).reshape(
            batch, 2 * height, 2 * width, self.features)
        return y + bias.astype(x.dtype)


def _pool_windows(x: jax.Array) -> jax.Array:
    batch, height, width, channels = x.shape
    if height % 2 or width % 2:
        raise ValueError(f"max_pool_2x2 needs even height and width, got {height}x{width}")
    return x.reshape(batch, height // 2, 2, width // 2, 2, channels)


def _first_max_mask(windows: jax.Array, pooled: jax.Array) -> jax.Array:
    """1 at the first maximum (row-major order) of each 2x2 window, as XLA's select-and-scatter."""
    hit = windows == pooled[:, :, None, :, None, :]
    a, b = hit[:, :, 0, :, 0], hit[:, :, 0, :, 1]
    c, d = hit[:, :, 1, :, 0], hit[:, :, 1, :, 1]
    b = b & ~a
    c = c & ~(a | b)
    d = d & ~(a | b | c)
    top = jnp.stack([a, b], axis=3)  # (B, H/2, W/2, 2, C)
    bottom = jnp.stack([c, d], axis=3)
    return jnp.stack([top, bottom], axis=2)  # (B, H/2, 2, W/2, 2, C)


@jax.custom_vjp
def max_pool_2x2(x: jax.Array) -> jax.Array:
    """2x2 max pooling, stride 2: (B, H, W, C) -> (B, H/2, W/2, C); H and W must be even.

    Same values and gradients as `flax.linen.max_pool(x, (2, 2), (2, 2))`: on ties the gradient
    goes to the first maximum of the window (after a ReLU ties at 0 are common), not split evenly
    as the gradient of `jnp.max` would.
    """
    return _pool_windows(x).max(axis=(2, 4))


def _max_pool_forward(x):
    pooled = max_pool_2x2(x)
    return pooled, (x, pooled)


def _max_pool_backward(residuals, grad):
    x, pooled = residuals
    mask = _first_max_mask(_pool_windows(x), pooled)
    spread = jnp.where(mask, grad[:, :, None, :, None, :], jnp.zeros((), grad.dtype))
    return (spread.reshape(x.shape),)


max_pool_2x2.defvjp(_max_pool_forward, _max_pool_backward)
