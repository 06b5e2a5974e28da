"""The DR network: a U-Net and the refiner that wraps it with warping and normalisation."""

from drjax.models.refiner import EXTRA_INPUTS, DepthRefiner
from drjax.models.unet import UNet

__all__ = ["EXTRA_INPUTS", "DepthRefiner", "UNet"]
