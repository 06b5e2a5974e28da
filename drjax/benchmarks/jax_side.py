"""The drjax side of the benchmark: the UNet train step and inference, and the full refiner."""

from __future__ import annotations

import functools
import time

# isort: off
import drjax  # noqa: F401  (applies the fast XLA CPU flags before jax starts)
import jax
import jax.numpy as jnp
import numpy as np
import optax
# isort: on

from drjax import losses
from drjax.models import DepthRefiner, UNet

if __package__:
    from . import workload as wl
else:  # run by path inside a benchmark worker
    import workload as wl


def device_name() -> str:
    device = jax.devices()[0]
    if device.platform == "cpu":
        return f"cpu: {wl.cpu_name()}"
    return f"{device.platform}: {device.device_kind}"


def _cost(compiled, key: str) -> float | None:
    """One entry of XLA's cost analysis of a call (None where the backend has none)."""
    try:
        cost = compiled.cost_analysis()
    except Exception:  # noqa: BLE001  (backends without cost analysis)
        return None
    if isinstance(cost, list | tuple):
        cost = cost[0] if cost else {}
    return float(cost[key]) if cost and key in cost else None


def cost_flops(compiled) -> float | None:
    """FLOPs of one call as XLA's cost analysis counts them."""
    return _cost(compiled, "flops")


def cost_bytes(compiled) -> float | None:
    """Bytes read and written by one call as XLA's cost analysis counts them."""
    return _cost(compiled, "bytes accessed")


def make_train_step(model: UNet, optimizer: optax.GradientTransformation):
    """A jitted Adam step of the UNet on the relative depth loss; params and state donated."""

    def loss_fn(params, batch):
        residual = model.apply(params, batch["x"])[..., 0]
        return losses.relative_depth_loss(
            residual, batch["depth_backbone"], batch["depth_gt"], batch["valid"])

    @functools.partial(jax.jit, donate_argnums=(0, 1))
    def train_step(params, opt_state, batch):
        loss, grads = jax.value_and_grad(loss_fn)(params, batch)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, loss

    return train_step


def make_unet_infer(model: UNet, height: int, width: int):
    """Jitted inference on (B, H, W, 7): edge-pad to a multiple of 8, run, crop to (B, H, W)."""
    padded_h, padded_w = wl.padded_size(height, width)

    @jax.jit
    def infer(params, x):
        x = jnp.pad(x, ((0, 0), (0, padded_h - height), (0, padded_w - width), (0, 0)),
                    mode="edge")
        return model.apply(params, x)[:, :height, :width, 0]

    return infer


def refiner_inputs(workload: wl.Workload) -> dict[str, np.ndarray]:
    """KITTI-like inputs for DepthRefiner: images in [0, 1], disparity 1-100 px, f 721 px."""
    rng = np.random.default_rng(0)
    shape = (workload.batch, workload.height, workload.width)
    return {
        "left": rng.uniform(size=shape + (3,)).astype(np.float32),
        "right": rng.uniform(size=shape + (3,)).astype(np.float32),
        "disparity_backbone": rng.uniform(1.0, 100.0, shape).astype(np.float32),
        "focal": np.full((workload.batch,), 721.0, np.float32),
        "baseline": np.full((workload.batch,), 0.54, np.float32),
    }


def random_params(model, *example_args, **example_kwargs):
    """Parameters shaped as `model.init` makes them, filled from numpy (lecun-normal scale).

    Values do not change the timing; building them in numpy avoids compiling Flax's random
    initialisers, which takes longer than compiling the train step itself on 2 busy cores.
    """
    rng = np.random.default_rng(0)
    shapes = jax.eval_shape(lambda: model.init(jax.random.key(0), *example_args,
                                               **example_kwargs))

    def fill(leaf):
        fan_in = int(np.prod(leaf.shape[:-1])) if len(leaf.shape) > 1 else 0
        if not fan_in:
            return np.zeros(leaf.shape, leaf.dtype)
        return (rng.standard_normal(leaf.shape) / np.sqrt(fan_in)).astype(leaf.dtype)

    return jax.device_put(jax.tree.map(fill, shapes))


class JaxSide:
    """Serves one workload to the worker protocol: setup(), run(n) -> seconds per call."""

    framework = "drjax"

    def __init__(self, workload: wl.Workload):
        self.workload = workload
        self.info: dict = {"device": device_name(), "version": jax.__version__}

    def setup(self) -> None:
        # Everything is built inside jit: eager ops would each compile (seconds, under load).
        w = self.workload
        if w.task == "peak":
            n = w.height
            a, b = jax.jit(lambda: (jnp.ones((n, n)) * 0.5, jnp.ones((n, n)) * 0.25))()
            matmul = jax.jit(jnp.dot)
            self._call = lambda: matmul(a, b)
            self.info["flops"] = 2.0 * n**3
            self._time_first_call()
            return
        if w.task == "refiner":
            model = DepthRefiner(features=w.features)
            inputs = jax.device_put(refiner_inputs(w))
            params = random_params(model, **inputs)
            fn = jax.jit(lambda p, i: model.apply(p, **i)["depth"])
            args = (params, inputs)
        else:
            model = UNet(w.features)
            params = random_params(model, jnp.zeros((1, 8, 8, wl.IN_CHANNELS)))
            batch = jax.device_put(wl.make_batch(w))
            if w.task == "train":
                optimizer = optax.adam(wl.LEARNING_RATE)
                fn = make_train_step(model, optimizer)
                args = (params, jax.jit(optimizer.init)(params), batch)
            elif w.task == "infer":
                fn = make_unet_infer(model, w.height, w.width)
                args = (params, batch["x"])
            else:
                raise ValueError(f"unknown task {w.task!r}")
        self.info["parameters"] = int(sum(np.prod(p.shape) for p in jax.tree.leaves(params)))
        start = time.perf_counter()
        compiled = fn.lower(*args).compile()
        self.info["compile_s"] = time.perf_counter() - start
        self.info["flops"] = cost_flops(compiled)
        self.info["bytes_accessed"] = cost_bytes(compiled)
        try:  # XLA's buffer assignment: deterministic, unlike peak RSS
            self.info["xla_temp_bytes"] = int(compiled.memory_analysis().temp_size_in_bytes)
        except Exception:  # noqa: BLE001  (backends without memory analysis)
            self.info["xla_temp_bytes"] = None
        if w.task == "train":
            state = list(args)

            def call():
                state[0], state[1], loss = compiled(*state)
                return loss

            self._call = call
        else:
            self._call = lambda: compiled(*args)
        self._time_first_call()

    def _time_first_call(self) -> None:
        start = time.perf_counter()
        jax.block_until_ready(self._call())
        self.info["first_call_s"] = time.perf_counter() - start

    def run(self, n: int) -> list[float]:
        times = []
        for _ in range(n):
            start = time.perf_counter()
            jax.block_until_ready(self._call())
            times.append(time.perf_counter() - start)
        return times

    def device_peak_bytes(self) -> int | None:
        stats = jax.devices()[0].memory_stats() or {}
        peak = stats.get("peak_bytes_in_use")
        return int(peak) if peak is not None else None
