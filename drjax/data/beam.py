"""The scalable path of `drjax prepare`: TFDS's own Apache Beam support (extra `drjax[beam]`).

The builder is the same as the local one, except that `_generate_examples` returns a Beam
transform, so TFDS runs the readers and the backbone as a Beam pipeline (the DirectRunner on
one machine, or Dataflow/Flink/Spark through `beam_options`) and writes the same array_record
shards. apache_beam is imported only when a pipeline is built.
"""

from __future__ import annotations

import tensorflow_datasets as tfds

from drjax.data import records
from drjax.data.tfds_builder import DrjaxStereo
from drjax.errors import ConfigError

DATASET_NAME = "drjax_stereo_beam"


def default_beam_options(workers: int) -> list[str]:
    """DirectRunner flags: `workers` worker processes on this machine."""
    return [
        "--runner=DirectRunner",
        "--direct_running_mode=multi_processing",
        f"--direct_num_workers={int(workers)}",
    ]


class _RecordFn:
    """A Beam DoFn body: (id, fold) -> (id, feature dict); builds reader and backbone once."""

    def __init__(self, reader, backbone_spec):
        self.reader, self.backbone_spec = reader, backbone_spec
        self._ready = False

    def __call__(self, task):
        if not self._ready:
            records.init_worker(self.reader, self.backbone_spec)
            self._ready = True
        record = records.make_record(task)
        return record["id"], record


class DrjaxStereoBeam(DrjaxStereo):
    """DrjaxStereo whose examples are made by a Beam pipeline."""

    def __init__(self, *, tasks: dict, reader, backbone_spec, metadata: dict, **kwargs):
        self._tasks, self._reader, self._backbone_spec = dict(tasks), reader, backbone_spec
        super().__init__(splits={name: None for name in tasks}, metadata=metadata, **kwargs)

    def _generate_examples(self, split):
        import apache_beam as beam

        return (
            beam.Create(list(self._tasks[split]))
            | beam.Reshuffle()  # spread the work over the workers
            | beam.Map(_RecordFn(self._reader, self._backbone_spec))
        )


def build_with_beam(
    temp, reader, backbone_spec, by_split, metadata, *, workers: int, beam_options=None
):
    """Builds the data set in `temp` with Beam; returns the folder holding dataset_info.json."""
    try:  # apache_beam is an optional extra, so it is imported only here and in the builder
        import apache_beam  # noqa: F401
        from apache_beam.options.pipeline_options import PipelineOptions
    except ImportError:
        raise ConfigError("the Beam runner needs apache-beam: pip install 'drjax[beam]'") from None
    tfds.disable_progress_bar()
    options = PipelineOptions(list(beam_options or default_beam_options(workers)))
    builder = DrjaxStereoBeam(
        tasks=by_split,
        reader=reader,
        backbone_spec=backbone_spec,
        metadata=metadata,
        data_dir=str(temp),
        file_format="array_record",
    )
    builder.download_and_prepare(
        download_dir=str(temp / "downloads"),
        download_config=tfds.download.DownloadConfig(try_download_gcs=False, beam_options=options),
    )
    return temp / DATASET_NAME / str(builder.version)
