"""Scale: the sharded step equals the one-device step; two processes equal one process."""

import json
import os
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest
from _train_fakes import make_batch

from drjax import distributed, train
from drjax.configuration import load_config
from drjax.errors import ConfigError

STEPS = 2
GLOBAL_BATCH = 4


def test_global_batch_must_split_over_devices():
    assert distributed.local_batch_size(8, device_count=4, process_count=2) == 4
    with pytest.raises(ConfigError, match=r"batch_size=6 is not divisible by the 4 devices.*"
                                          r"--config.train.batch_size=4"):
        distributed.local_batch_size(6, device_count=4, process_count=1)


def test_distributed_initialises_only_when_asked_or_launched():
    assert distributed.maybe_initialize(environ={}) is False
    wants = distributed._environment_wants_distributed
    assert wants({"SLURM_NTASKS": "4", "SLURM_JOB_ID": "7"})
    assert not wants({"SLURM_NTASKS": "1", "SLURM_JOB_ID": "7"})
    assert wants({"TPU_WORKER_HOSTNAMES": "host-0,host-1"})
    assert not wants({"TPU_WORKER_HOSTNAMES": "host-0"})
    assert wants({"DRJAX_COORDINATOR_ADDRESS": "10.0.0.1:1234"})


def train_a_few_steps(mesh, *, process_index=0, process_count=1, initial=None):
    """STEPS steps of the smoke model on fixed global batches; each process feeds its rows."""
    config = load_config("configs/smoke.py")
    step, optimizer = train.compiled_train_step(config, mesh)
    model = train.build_model(config.model)
    state = train.create_sharded_state(model, optimizer, config, mesh)
    if initial is not None:
        state = jax.device_put(initial, distributed.replicated_sharding(mesh))
    rows = GLOBAL_BATCH // process_count
    losses = []
    for position in range(STEPS):
        batch = make_batch(0, position, batch_size=GLOBAL_BATCH, height=32, width=64)
        local = {k: v[process_index * rows:(process_index + 1) * rows] for k, v in batch.items()}
        state, metrics = step(state, distributed.global_batch(local, mesh))
        losses.append(float(np.asarray(metrics["loss"].addressable_data(0))))
    params = [np.asarray(x.addressable_data(0)) for x in jax.tree.leaves(state.params)]
    return losses, params


@pytest.fixture(scope="module")
def four_devices():
    assert jax.device_count() == 4  # tests/conftest.py forces 4 host devices
    return train_a_few_steps(distributed.make_mesh())


def test_four_device_step_matches_one_device(four_devices):
    one = jax.sharding.Mesh(np.asarray(jax.devices()[:1]), (distributed.DATA_AXIS,))
    losses, params = train_a_few_steps(one)
    np.testing.assert_allclose(losses, four_devices[0], rtol=1e-5)
    assert losses[1] != losses[0]  # the parameters did move
    for a, b in zip(params, four_devices[1], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


WORKER = """
import json, sys
import numpy as np
from drjax import distributed
process_id, port, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
distributed.maybe_initialize(coordinator_address="127.0.0.1:" + port, num_processes=2,
                             process_id=process_id)
import jax
from test_distributed import train_a_few_steps
assert jax.process_count() == 2 and jax.device_count() == 4, jax.devices()
losses, params = train_a_few_steps(distributed.make_mesh(), process_index=process_id,
                                   process_count=2)
if process_id == 0:
    np.savez(out, *params)
print(json.dumps(losses))
"""


def test_two_processes_agree_with_one(four_devices, tmp_path):
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = str(probe.getsockname()[1])
    here = os.path.dirname(os.path.abspath(__file__))
    # Two local CPU devices per process: four global devices, as in the one-process run.
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([here, os.environ.get("PYTHONPATH", "")]),
               XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = tmp_path / "params.npz"
    workers = [
        subprocess.Popen([sys.executable, "-c", WORKER, str(i), port, str(out)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for i in range(2)
    ]
    results = [w.communicate(timeout=240) for w in workers]
    for worker, (_stdout, stderr) in zip(workers, results, strict=True):
        assert worker.returncode == 0, stderr[-3000:]
    for stdout, _ in results:
        np.testing.assert_allclose(json.loads(stdout.strip().splitlines()[-1]), four_devices[0],
                                   rtol=1e-5)
    saved = np.load(out)
    for i, expected in enumerate(four_devices[1]):
        np.testing.assert_allclose(saved[f"arr_{i}"], expected, rtol=1e-4, atol=1e-6)
