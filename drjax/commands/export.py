"""`drjax export`: the trained refiner as a jax.export (StableHLO) file plus a JSON manifest."""

from __future__ import annotations


def configure(parser):
    parser.add_argument("--checkpoint", required=True, help="training workdir (drjax train --workdir)")
    parser.add_argument("--out", required=True, help="file to write, e.g. refiner.jax (+ .json)")
    parser.add_argument("--platforms", default="cpu,cuda,tpu",
                        help="comma-separated platforms the artifact runs on (default: cpu,cuda,tpu)")


def run(args) -> int:
    from drjax import export

    platforms = tuple(p.strip() for p in args.platforms.split(",") if p.strip())
    manifest = export.export_checkpoint(args.checkpoint, args.out, platforms=platforms)
    shape = ("any H, W" if manifest["size_multiple"] == 1
             else f"H, W multiples of {manifest['size_multiple']}")
    print(f"wrote {args.out} and {export.manifest_path(args.out)} "
          f"({', '.join(manifest['platforms'])}; batch and size symbolic: {shape})")
    print(f"load it with drjax.export.load_exported({str(args.out)!r}) or plain "
          "jax.export.deserialize (see the manifest's inputs)")
    return 0
