"""A backbone as Python (docs/YOUR_BACKBONE.md): your own network, called as a function, prepares
a KITTI 2015 data set and refines depth for new pairs through drjax's Python API.

    python examples/your_backbone.py --kitti data_scene_flow --out runs/your_backbone_py

`my_network` here is a numpy stand-in (winner-take-all block matching) so that the example runs
anywhere (tests/test_your_backbone.py runs it); a PyTorch model plugs in the same way:

    model = RAFTStereo(...).eval()          # yours, weights loaded

    @torch.no_grad()
    def my_network(left, right):            # (H, W, 3) uint8 RGB each
        to = lambda im: torch.from_numpy(im).permute(2, 0, 1)[None].float().cuda()
        disparity = model(to(left), to(right))    # (1, 1, H, W), px, positive
        return disparity[0, 0].cpu().numpy()      # (H, W) float, 0 or inf = no estimate
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from drjax.backbones.custom import from_callable
from drjax.data.prepare import prepare_dataset
from drjax.infer import infer_folder

MAX_DISPARITY = 32  # px: the largest disparity my_network searches


def my_network(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Winner-take-all sum of absolute differences over 5x5 windows, disparities
    1..MAX_DISPARITY - 1 px; 0 (no estimate) where the best match leaves the right image."""
    grey = lambda image: image.astype(np.float32).mean(axis=2)  # noqa: E731
    a, b = grey(left), grey(right)
    height, width = a.shape
    out_of_view = 255.0  # the cost of a pixel whose match lies left of the right image
    costs = np.full((MAX_DISPARITY, height, width), out_of_view, np.float32)
    for d in range(1, MAX_DISPARITY):
        costs[d, :, d:] = np.abs(a[:, d:] - b[:, : width - d])
    costs[0] = out_of_view  # 0 is "no estimate", never a match
    padded = np.pad(costs, ((0, 0), (3, 2), (3, 2)), mode="edge")
    table = padded.cumsum(1).cumsum(2)  # 5x5 box sums through a summed-area table
    boxed = table[:, 5:, 5:] - table[:, :-5, 5:] - table[:, 5:, :-5] + table[:, :-5, :-5]
    disparity = np.argmin(boxed, axis=0).astype(np.float32)
    disparity[disparity > np.arange(width)[None, :]] = 0
    return disparity


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--kitti", required=True, help="the KITTI 2015 root")
    parser.add_argument("--out", default="runs/your_backbone_py")
    parser.add_argument("--checkpoint", default="shipped",
                        help="a refiner: 'shipped', or a workdir fine-tuned on the data set")
    args = parser.parse_args(argv)
    kitti, out = pathlib.Path(args.kitti), pathlib.Path(args.out)

    backbone = from_callable(my_network, max_disparity=MAX_DISPARITY)
    # 1. A prepared data set with my_network's disparities (then `drjax train`, `drjax kfold`,
    #    `drjax eval` on it, as with --backbone files).
    data = prepare_dataset("kitti2015", root=kitti, data_dir=out / "data", backbone=backbone,
                           num_folds=10, test_fraction=0.2, overwrite=True, on_summary=print)
    # 2. Refined depth for KITTI's test pairs, my_network run on each.
    report = infer_folder(str(kitti / "testing" / "image_2" / "*_10.png"),
                          str(kitti / "testing" / "image_3" / "*_10.png"),
                          calib=str(kitti / "testing" / "calib_cam_to_cam" / "*.txt"),
                          checkpoint=args.checkpoint, backbone=backbone, out_dir=out / "depth",
                          formats_=("npy", "preview"))
    print(f"prepared {data}; wrote {len(report.written)} depth map(s) to {report.out_dir}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
