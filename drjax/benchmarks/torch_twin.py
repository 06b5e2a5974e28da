"""The PyTorch twin of drjax's U-Net: same layers, parameter count, loss and optimiser.

Layers mirror `drjax.models.unet.UNet`: per level two 3x3 convs (padding 1) + ReLU, 2x2 max-pool,
2x2 stride-2 transposed-conv upsampling, concatenation [upsampled, skip], 1x1 head. Channels-last
memory format, which is PyTorch's fastest CPU layout here (MEASURED: 3.4 s vs 5.0 s NCHW).
Only the benchmark imports this module; torch is never a dependency of drjax. Run directly, it
prints the twin's parameter count and times a few channels-last train steps:

    python -m drjax.benchmarks.torch_twin --batch 4 --height 256 --width 512 --steps 3
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn

if __package__:
    from . import workload as wl
else:  # run by path inside a benchmark worker, without importing drjax (and jax)
    import workload as wl


class ConvBlock(nn.Sequential):
    def __init__(self, cin: int, cout: int):
        super().__init__(
            nn.Conv2d(cin, cout, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(cout, cout, 3, padding=1), nn.ReLU(inplace=True),
        )


class TwinUNet(nn.Module):
    """(B, Cin, H, W) -> (B, 1, H, W); H, W divisible by 2 ** (len(features) - 1)."""

    def __init__(self, features=wl.FEATURES, in_channels: int = wl.IN_CHANNELS):
        super().__init__()
        self.down = nn.ModuleList()
        cin = in_channels
        for width in features:
            self.down.append(ConvBlock(cin, width))
            cin = width
        self.up = nn.ModuleList()
        self.up_blocks = nn.ModuleList()
        for width in reversed(features[:-1]):
            self.up.append(nn.ConvTranspose2d(cin, width, 2, stride=2))
            self.up_blocks.append(ConvBlock(2 * width, width))
            cin = width
        self.head = nn.Conv2d(cin, 1, 1)
        nn.init.zeros_(self.head.weight)  # zero-init head, as drjax's UNet
        nn.init.zeros_(self.head.bias)
        self.pool = nn.MaxPool2d(2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for block in self.down[:-1]:
            x = block(x)
            skips.append(x)
            x = self.pool(x)
        x = self.down[-1](x)
        for up, block, skip in zip(self.up, self.up_blocks, reversed(skips), strict=True):
            x = block(torch.cat([up(x), skip], dim=1))
        return self.head(x)


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def relative_depth_loss(residual, depth_backbone, depth_gt, valid):
    """Same formula as drjax.losses.relative_depth_loss."""
    usable = (valid > 0) & (depth_backbone > 0)
    safe = torch.where(usable, depth_backbone, torch.ones_like(depth_backbone))
    target = (depth_gt - safe) / safe
    weights = usable.to(residual.dtype)
    total = torch.sum(torch.abs(target - residual) * weights)
    return total / torch.clamp(weights.sum(), min=1.0)


def device_name() -> str:
    if torch.cuda.is_available():
        return torch.cuda.get_device_name(0)
    return f"cpu: {wl.cpu_name()}"


class TorchSide:
    """Serves one workload to the worker protocol: setup(), run(n) -> seconds per call."""

    framework = "pytorch"

    def __init__(self, workload: wl.Workload):
        self.workload = workload
        self.device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
        self.info: dict = {"device": device_name(), "version": torch.__version__,
                           "threads": torch.get_num_threads()}

    def _tensor(self, array, channels_last=False):
        t = torch.from_numpy(array).to(self.device)
        if channels_last:
            t = t.permute(0, 3, 1, 2).contiguous(memory_format=torch.channels_last)
        return t

    def _sync(self):
        if self.device.type == "cuda":
            torch.cuda.synchronize()

    def setup(self) -> None:
        torch.manual_seed(0)
        w = self.workload
        if w.task == "peak":
            n = w.height
            self.a = torch.rand(n, n, device=self.device)
            self.b = torch.rand(n, n, device=self.device)
            self.info["flops"] = 2.0 * n**3
            self._call = lambda: torch.mm(self.a, self.b)
        else:
            self.model = TwinUNet(w.features).to(self.device).to(memory_format=torch.channels_last)
            self.info["parameters"] = parameter_count(self.model)
            if w.task == "train":
                self._setup_train()
            elif w.task == "infer":
                self._setup_infer()
            else:
                raise ValueError(f"the PyTorch twin has no task {w.task!r}")
        start = time.perf_counter()
        self._call()
        self._sync()
        self.info["first_call_s"] = time.perf_counter() - start

    def _setup_train(self) -> None:
        batch = wl.make_batch(self.workload)
        x = self._tensor(batch["x"], channels_last=True)
        rest = [self._tensor(batch[k]) for k in ("depth_backbone", "depth_gt", "valid")]
        optimizer = torch.optim.Adam(self.model.parameters(), lr=wl.LEARNING_RATE)

        def step():
            optimizer.zero_grad(set_to_none=True)
            residual = self.model(x)[:, 0]
            loss = relative_depth_loss(residual, *rest)
            loss.backward()
            optimizer.step()
            return loss

        self._call = step

    def _setup_infer(self) -> None:
        w = self.workload
        x = self._tensor(wl.make_batch(w)["x"], channels_last=True)
        pad_h, pad_w = (p - s for p, s in zip(wl.padded_size(w.height, w.width),
                                               (w.height, w.width), strict=True))
        self.model.eval()

        def infer():
            with torch.inference_mode():
                padded = nn.functional.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
                return self.model(padded)[:, 0, : w.height, : w.width]

        self._call = infer

    def run(self, n: int) -> list[float]:
        times = []
        for _ in range(n):
            start = time.perf_counter()
            self._call()
            self._sync()  # CPU eager ops have finished when they return
            times.append(time.perf_counter() - start)
        return times

    def device_peak_bytes(self) -> int | None:
        if self.device.type == "cuda":
            return int(torch.cuda.max_memory_allocated())
        return None


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description="Times the PyTorch twin's train step.")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--height", type=int, default=256)
    parser.add_argument("--width", type=int, default=512)
    parser.add_argument("--steps", type=int, default=3)
    args = parser.parse_args(argv)
    side = TorchSide(wl.Workload("train", args.batch, args.height, args.width))
    side.setup()
    times = side.run(args.steps)
    print(f"parameters {side.info['parameters']:,}; median train step "
          f"{statistics.median(times):.3f} s on {side.info['device']}")


if __name__ == "__main__":
    main()
