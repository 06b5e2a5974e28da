"""Compatibility alias (not installed): the shipped backbone stage, now
`configs/backbone_synthetic.py:stage=20`; kept while configs/backbone_rich_world.py imports it."""

import backbone_synthetic


def get_config(arg=None):
    return backbone_synthetic.get_config(arg or f"stage={backbone_synthetic.SHIPPED_STAGE}")
