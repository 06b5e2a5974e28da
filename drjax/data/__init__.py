"""Data: the synthetic stereo world, file formats, data-set readers, TFDS preparation, pipeline.

Heavy modules (tensorflow_datasets, grain) are imported only by `prepare` and `pipeline`.
"""
