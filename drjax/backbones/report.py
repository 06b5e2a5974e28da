"""Moved to drjax.backbone_report (evaluation lives beside drjax.evaluate, not among the backbones);
this name stays so that `from drjax.backbones import report` keeps working."""

import sys

from drjax import backbone_report

sys.modules[__name__] = backbone_report
