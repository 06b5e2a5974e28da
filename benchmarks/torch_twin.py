"""The PyTorch twin of drjax's U-Net, for use outside `drjax bench`.

The twin lives in the package (drjax/benchmarks/torch_twin.py) so `drjax bench` works from any
install with the `bench` extra; this script re-exports it and, run directly, prints its parameter
count and times a few channels-last train steps:

    python benchmarks/torch_twin.py --batch 4 --height 256 --width 512 --steps 3
"""

from __future__ import annotations

import argparse
import statistics

from drjax.benchmarks.torch_twin import TorchSide, TwinUNet, parameter_count, relative_depth_loss
from drjax.benchmarks.workload import Workload

__all__ = ["TorchSide", "TwinUNet", "parameter_count", "relative_depth_loss"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--height", type=int, default=256)
    parser.add_argument("--width", type=int, default=512)
    parser.add_argument("--steps", type=int, default=3)
    args = parser.parse_args()
    side = TorchSide(Workload("train", args.batch, args.height, args.width))
    side.setup()
    times = side.run(args.steps)
    print(f"parameters {side.info['parameters']:,}; median train step "
          f"{statistics.median(times):.3f} s on {side.info['device']}")


if __name__ == "__main__":
    main()
