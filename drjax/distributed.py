"""One code path from one CPU to many hosts: process set-up, the device mesh, global batches.

`jax.distributed.initialize` runs only when asked (arguments or DRJAX_* variables) or when a
launcher says this is one of several processes (SLURM with several tasks, a multi-host TPU VM,
JAX_COORDINATOR_ADDRESS); a plain single-process run never waits for a coordinator.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from drjax.errors import ConfigError

DATA_AXIS = "data"


def _environment_wants_distributed(environ) -> bool:
    if environ.get("DRJAX_COORDINATOR_ADDRESS") or environ.get("JAX_COORDINATOR_ADDRESS"):
        return True
    if int(environ.get("SLURM_NTASKS", "1") or 1) > 1 and "SLURM_JOB_ID" in environ:
        return True
    return "," in environ.get("TPU_WORKER_HOSTNAMES", "")


def maybe_initialize(
    *,
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    force: bool = False,
    environ=None,
) -> bool:
    """Initialises multi-process JAX when asked or when the environment says so.

    Call before any JAX computation. Explicit arguments win over DRJAX_COORDINATOR_ADDRESS,
    DRJAX_NUM_PROCESSES and DRJAX_PROCESS_ID; with none, `jax.distributed.initialize()` reads
    the launcher's environment (SLURM, TPU VM, ...). On CPU the collectives go through gloo.

    Returns:
      True if jax.distributed was initialised by this call.
    """
    environ = os.environ if environ is None else environ
    coordinator_address = coordinator_address or environ.get("DRJAX_COORDINATOR_ADDRESS")
    if num_processes is None and environ.get("DRJAX_NUM_PROCESSES"):
        num_processes = int(environ["DRJAX_NUM_PROCESSES"])
    if process_id is None and environ.get("DRJAX_PROCESS_ID"):
        process_id = int(environ["DRJAX_PROCESS_ID"])
    asked = force or coordinator_address is not None or (num_processes or 1) > 1
    if not (asked or _environment_wants_distributed(environ)):
        return False
    platforms = environ.get("JAX_PLATFORMS", "")
    if platforms in ("", "cpu") or "cpu" in platforms.split(","):
        # The default CPU client has no cross-process collectives; gloo has.
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    kwargs = {}
    if coordinator_address:
        kwargs["coordinator_address"] = coordinator_address
    if num_processes is not None:
        kwargs["num_processes"] = num_processes
    if process_id is not None:
        kwargs["process_id"] = process_id
    jax.distributed.initialize(**kwargs)
    return True


def make_mesh():
    """A 1-D mesh over every device of every process, axis "data"."""
    return Mesh(np.asarray(jax.devices()), (DATA_AXIS,))


def data_sharding(mesh):
    """Batch axis split over "data"."""
    return NamedSharding(mesh, PartitionSpec(DATA_AXIS))


def replicated_sharding(mesh):
    return NamedSharding(mesh, PartitionSpec())


def local_batch_size(global_batch_size: int, *, device_count: int, process_count: int) -> int:
    """The batch each process reads; the global batch must split evenly over the devices."""
    if global_batch_size <= 0:
        raise ConfigError(f"config.train.batch_size must be > 0, got {global_batch_size}")
    if global_batch_size % device_count:
        raise ConfigError(
            f"config.train.batch_size={global_batch_size} is not divisible by the {device_count} "
            f"devices in use; choose a multiple of {device_count} "
            f"(e.g. --config.train.batch_size="
            f"{device_count * max(1, global_batch_size // device_count)})"
        )
    return global_batch_size // process_count


def global_batch(local_batch: dict, mesh) -> dict:
    """Assembles each process's numpy batch into global jax.Arrays sharded over "data"."""
    sharding = data_sharding(mesh)
    return {
        key: jax.make_array_from_process_local_data(sharding, np.asarray(value))
        for key, value in local_batch.items()
    }
