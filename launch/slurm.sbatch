#!/usr/bin/env bash
# SLURM: one task per node (or per GPU), all running `drjax train`. jax.distributed.initialize()
# reads SLURM's variables (SLURM_NTASKS, SLURM_PROCID, the node list) by itself; drjax calls it
# because SLURM_NTASKS > 1. The workdir and the data set must be on a shared file system.
#
#   sbatch launch/slurm.sbatch configs/sceneflow.py /shared/runs/sceneflow --config.train.steps=100000
#
#SBATCH --job-name=drjax-train
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=16
#SBATCH --time=24:00:00
#SBATCH --output=drjax-%j.out
#SBATCH --requeue
# --requeue + the checkpoints make preemption harmless: the requeued job runs the same command
# and resumes from the latest checkpoint with the same data order and rng.
set -euo pipefail
config=${1:?config file}
workdir=${2:?shared workdir}
shift 2
srun drjax train --config "${config}" --workdir "${workdir}" "$@"
