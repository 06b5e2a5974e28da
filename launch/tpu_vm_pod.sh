#!/usr/bin/env bash
# A Cloud TPU VM pod slice (e.g. v4-32: 4 hosts): the same `drjax train` on every host.
# jax.distributed.initialize() finds the other hosts by itself on a TPU VM (TPU_WORKER_HOSTNAMES),
# so no coordinator flags are needed. The workdir must be one folder that every host sees
# (e.g. a Filestore/NFS mount, or a bucket mounted with gcsfuse) because Orbax checkpoints are
# written by all hosts together; the prepared data set likewise.
#
#   TPU_NAME=my-pod ZONE=us-central2-b launch/tpu_vm_pod.sh configs/sceneflow.py /mnt/shared/runs/sf
set -euo pipefail
: "${TPU_NAME:?set TPU_NAME}" "${ZONE:?set ZONE}"
config=${1:?config file}
workdir=${2:?shared workdir}
shift 2
overrides="$*"
# Once: install drjax on every host (from a checkout or a wheel you copied there).
gcloud compute tpus tpu-vm ssh "${TPU_NAME}" --zone "${ZONE}" --worker=all \
  --command "pip install -q 'jax[tpu]' && pip install -q -e ~/drjax"
gcloud compute tpus tpu-vm ssh "${TPU_NAME}" --zone "${ZONE}" --worker=all \
  --command "cd ~/drjax && drjax train --config ${config} --workdir ${workdir} ${overrides}"
