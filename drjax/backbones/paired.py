"""Moved to drjax.backbone_compare (evaluation lives beside drjax.evaluate, not among the
backbones); this name stays so that `from drjax.backbones import paired` keeps working."""

import sys

from drjax import backbone_compare

sys.modules[__name__] = backbone_compare
