"""`drjax export`: the trained refiner as a jax.export (StableHLO) file plus a JSON manifest."""

from __future__ import annotations


def configure(parser):
    parser.add_argument("--checkpoint", required=True,
                        help="training workdir (drjax train --workdir)")
    parser.add_argument("--out", required=True, help="file to write, e.g. refiner.jax (+ .json)")
    parser.add_argument("--platforms", default="cpu,cuda,tpu",
                        help="comma-separated platforms the artifact runs on "
                             "(default: cpu,cuda,tpu)")
    parser.add_argument("--with-backbone", action="store_true",
                        help="export one function from the rectified pair and calibration to "
                             "refined depth, with the learned backbone (DrStereo) in front of "
                             "the refiner")
    parser.add_argument("--backbone-checkpoint", default=None, metavar="DIR",
                        help="with --with-backbone: the backbone's weights folder or training "
                             "workdir (default: the weights shipped with drjax)")


def run(args) -> int:
    from drjax import export

    platforms = tuple(p.strip() for p in args.platforms.split(",") if p.strip())
    manifest = export.export_checkpoint(args.checkpoint, args.out, platforms=platforms,
                                        with_backbone=args.with_backbone,
                                        backbone_checkpoint=args.backbone_checkpoint)
    shape = ("any H, W" if manifest["size_multiple"] == 1
             else f"H, W multiples of {manifest['size_multiple']}")
    if manifest["includes_backbone"]:
        height, width = manifest["min_size"]
        shape += f", at least {height}x{width}"
    print(f"wrote {args.out} and {export.manifest_path(args.out)} "
          f"({', '.join(manifest['platforms'])}; batch and size symbolic: {shape})")
    if manifest["includes_backbone"]:
        backbone = manifest["backbone"]
        print(f"inputs: {', '.join(manifest['input_order'])} (the learned backbone "
              f"{backbone['architecture']}, weights {backbone['weights']}, runs inside)")
        trained_on = manifest.get("refiner_trained_on_backbone")
        if trained_on and trained_on.get("name") != "learned":
            print(f"note: the refiner was trained on {trained_on['name']} disparities, not the "
                  "learned backbone's; its refinement may not transfer")
    print(f"load it with drjax.export.load_exported({str(args.out)!r}) or plain "
          "jax.export.deserialize (see the manifest's inputs)")
    return 0
