"""The TFDS builder of prepared stereo data (array_record shards, no TensorFlow needed).

Images are handed to TFDS as PNG bytes (encoding arrays would need TensorFlow); float maps are
zlib-compressed tensors. The builder only writes what its `splits` generators yield.
"""

from __future__ import annotations

import numpy as np
import tensorflow_datasets as tfds

FEATURE_KEYS = (
    "left",
    "right",
    "disparity_backbone",
    "backbone_valid",
    "disparity_gt",
    "depth_gt",
    "valid",
    "focal",
    "baseline",
    "doffs",
    "max_disparity",
    "id",
    "fold",
)


def stereo_features() -> tfds.features.FeaturesDict:
    image = dict(shape=(None, None, 3), dtype=np.uint8, encoding_format="png")
    float_map = dict(shape=(None, None), dtype=np.float32, encoding="zlib")
    mask = dict(shape=(None, None), dtype=np.uint8, encoding="zlib")
    return tfds.features.FeaturesDict(
        {
            "left": tfds.features.Image(**image),
            "right": tfds.features.Image(**image),
            "disparity_backbone": tfds.features.Tensor(**float_map),
            "backbone_valid": tfds.features.Tensor(**mask),
            "disparity_gt": tfds.features.Tensor(**float_map),
            "depth_gt": tfds.features.Tensor(**float_map),
            "valid": tfds.features.Tensor(**mask),
            "focal": tfds.features.Scalar(dtype=np.float32),
            "baseline": tfds.features.Scalar(dtype=np.float32),
            "doffs": tfds.features.Scalar(dtype=np.float32),
            "max_disparity": tfds.features.Scalar(dtype=np.float32),
            "id": tfds.features.Text(),
            "fold": tfds.features.Scalar(dtype=np.int64),
        }
    )


class DrjaxStereo(tfds.core.GeneratorBasedBuilder):
    """Stereo pairs with a backbone's disparity, ground truth and calibration."""

    VERSION = tfds.core.Version("1.0.0")
    RELEASE_NOTES = {"1.0.0": "First format: the feature keys of drjax.data.tfds_builder."}

    def __init__(self, *, splits, metadata: dict, **kwargs):
        """splits: {name: callable() -> iterator of (key, feature dict)}; metadata: JSON-able."""
        self._split_factories = dict(splits)
        self._drjax_metadata = tfds.core.MetadataDict(metadata)
        super().__init__(**kwargs)

    def _info(self) -> tfds.core.DatasetInfo:
        return tfds.core.DatasetInfo(
            builder=self,
            description="drjax prepared stereo data (see drjax.data.prepare).",
            features=stereo_features(),
            metadata=self._drjax_metadata,
        )

    # TFDS prints "Downloading and preparing ... to <temporary folder>" to stdout; prepare
    # reports the final folder itself.
    def _log_download_bytes(self):
        pass

    def _log_download_done(self):
        pass

    def _split_generators(self, dl_manager):
        return {name: self._generate_examples(name) for name in self._split_factories}

    def _generate_examples(self, split):
        yield from self._split_factories[split]()
