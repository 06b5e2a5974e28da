#!/usr/bin/env bash
# Several drjax training processes on one machine (a CPU box, or one process per GPU), talking
# through jax.distributed on localhost. Each process reads its own slice of the data set.
#
#   launch/local_multiprocess.sh NUM_PROCESSES configs/smoke.py /tmp/run [--config.a.b=v ...]
#
# Every process runs the same entry point, `drjax train`; the DRJAX_* variables make it call
# jax.distributed.initialize (CPU collectives go through gloo). config.train.batch_size is the
# global batch: it must be a multiple of the total device count.
set -euo pipefail
num_processes=${1:?usage: $0 NUM_PROCESSES CONFIG WORKDIR [overrides...]}
config=${2:?config file}
workdir=${3:?workdir}
shift 3
port=${DRJAX_PORT:-$((20000 + RANDOM % 20000))}
# One CPU device per process unless the caller chose otherwise.
export XLA_FLAGS=${XLA_FLAGS:---xla_force_host_platform_device_count=1}
pids=()
cleanup() { for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done; }
trap cleanup EXIT INT TERM
for ((i = 0; i < num_processes; i++)); do
  DRJAX_COORDINATOR_ADDRESS="127.0.0.1:${port}" DRJAX_NUM_PROCESSES="${num_processes}" \
  DRJAX_PROCESS_ID="${i}" drjax train --config "${config}" --workdir "${workdir}" "$@" &
  pids+=("$!")
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=$?; done
trap - EXIT
exit "${status}"
