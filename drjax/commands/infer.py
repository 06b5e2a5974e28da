"""`drjax infer`: refined depth, point clouds and previews for your own stereo pairs."""

from __future__ import annotations

import sys

FORMAT_HELP = "comma-separated output formats (default: all): npy,png16,pfm,ply,preview"


def configure(parser):
    parser.add_argument("--checkpoint", required=True,
                        help="training workdir (drjax train --workdir), refiner weights folder "
                        "(drjax refiner package), or 'shipped': the pretrained refiner drjax "
                        "ships, trained on the learned backbone")
    parser.add_argument("--left", required=True,
                        help="glob of left images, e.g. 'scenes/*/im0.png'")
    parser.add_argument("--right", required=True,
                        help="glob of right images, matched to the left ones")
    calib = parser.add_argument_group("calibration (a file, or --focal and --baseline)")
    calib.add_argument("--calib", help="KITTI calib_cam_to_cam.txt or Middlebury calib.txt "
                       "(a glob with wildcards gives one file per pair)")
    calib.add_argument("--focal", type=float, help="focal length, pixels")
    calib.add_argument("--baseline", type=float, help="baseline, metres")
    calib.add_argument("--doffs", type=float, default=0.0, help="principal-point offset, pixels")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--disparity",
                        help="glob of backbone disparity maps (.pfm, .npy, KITTI .png)")
    source.add_argument("--backbone", choices=["sgbm", "learned"], default=None,
                        help="compute the backbone disparity (default when --disparity is "
                        "absent: the backbone the checkpoint was trained on, else sgbm)")
    parser.add_argument("--backbone-checkpoint", default=None,
                        help="--backbone learned: a weights folder or backbone training workdir "
                        "(default: the one the refiner was trained on, else the shipped weights)")
    parser.add_argument("--max-disparity", type=int, default=None,
                        help="SGBM search range in pixels "
                        "(default: the calibration's ndisp or 128)")
    parser.add_argument("--out", required=True, help="output folder (created if missing)")
    parser.add_argument("--format", default=",".join(["npy", "png16", "pfm", "ply", "preview"]),
                        help=FORMAT_HELP)
    parser.add_argument("--save-backbone", action="store_true",
                        help="also write the backbone's depth as STEM.backbone.npy")
    parser.add_argument("--batch-size", type=int, default=None,
                        help="pairs per step (default: one per device)")
    parser.add_argument("--fail-fast", action="store_true",
                        help="stop at the first unusable pair instead of skipping it")
    parser.add_argument("--skip-existing", action="store_true",
                        help="keep pairs whose outputs all exist (resume an interrupted run)")


def _camera(args):
    from drjax import infer
    from drjax.errors import InputError
    from drjax.geometry import Calibration

    if args.calib and (args.focal is not None or args.baseline is not None):
        raise InputError("give either --calib or --focal/--baseline, not both")
    if args.calib:
        import glob

        return None if glob.has_magic(args.calib) else infer.read_camera(args.calib)
    if args.focal is None or args.baseline is None:
        raise InputError("a calibration is needed: --calib FILE, or --focal F --baseline B")
    return infer.CameraInfo(Calibration(args.focal, args.baseline, args.doffs),
                            max_disparity=args.max_disparity)


def choose_backbone(args, warn=None):
    """The backbone callable for pairs without a disparity file (None: SGBM sized per pair).

    Without --backbone it is the one recorded in the refiner checkpoint; a backbone other than
    the recorded one is used as asked, with one warning naming both.
    """
    from drjax import loading
    from drjax.backbones import learned, make_backbone

    warn = warn or (lambda text: print(f"drjax infer: warning: {text}", file=sys.stderr))
    record = loading.read_backbone_record(args.checkpoint) or {}
    recorded = record.get("name")
    if args.backbone_checkpoint is not None and args.disparity:
        raise ValueError("--backbone-checkpoint applies to --backbone learned, not --disparity")
    if args.disparity:
        chosen, checkpoint = "files", None
    else:
        chosen = args.backbone or (recorded if recorded in ("sgbm", "learned") else "sgbm")
        checkpoint = args.backbone_checkpoint
        if chosen == "learned" and checkpoint is None and recorded == "learned":
            checkpoint = record.get("checkpoint")
        if args.backbone_checkpoint is not None and chosen != "learned":
            raise ValueError("--backbone-checkpoint only applies to --backbone learned")
    if recorded and (chosen != recorded or (
            chosen == "learned"
            and not learned.recorded_on_weights(record, checkpoint))):
        def describe(name, weights):
            return f"{name!r}" + (f" ({weights or 'shipped weights'})" if name == "learned" else "")

        warn(f"the refiner in {args.checkpoint} was trained on backbone "
             f"{describe(recorded, record.get('checkpoint'))}; running it on "
             f"{describe(chosen, checkpoint)} as asked")
    if chosen == "learned":
        return make_backbone("learned", checkpoint=checkpoint)
    if chosen == "sgbm" and args.max_disparity:
        return make_backbone("sgbm", num_disparities=-(-args.max_disparity // 16) * 16)
    return None


def _refine_all(args, pairs, skipped, *, formats, camera):
    from tqdm import tqdm

    from drjax import infer
    from drjax.loading import load_for_inference

    model, params, _ = load_for_inference(args.checkpoint)
    refiner = infer.BatchRefiner(model, params, batch_size=args.batch_size)
    backbone = choose_backbone(args)
    with tqdm(total=len(pairs), unit="pair", desc="drjax infer", disable=None,
              file=sys.stderr) as bar:
        return infer.infer_files(
            pairs, refiner=refiner, camera=camera, out_dir=args.out, formats_=formats,
            save_backbone=args.save_backbone, backbone=backbone, fail_fast=args.fail_fast,
            skip_existing=args.skip_existing, skipped=skipped, on_progress=bar.update,
        )


def run(args) -> int:
    from drjax import folder_lock, infer, writers

    formats = writers.check_formats([f.strip() for f in args.format.split(",") if f.strip()])
    camera = _camera(args)
    pairs, skipped = infer.match_pairs(args.left, args.right, disparity=args.disparity,
                                       calibration=args.calib)
    # Held before a killed run's temporaries are removed: a second run on --out is refused
    # at once, without touching the first one's files.
    with folder_lock.hold(infer.check_output_dir(args.out), "drjax infer"):
        infer.prepare_output_dir(args.out)  # fail before the model loads
        report = _refine_all(args, pairs, skipped, formats=formats, camera=camera)
    for problem in report.skipped:
        print(f"drjax infer: skipped {problem.name}: {problem.reason}", file=sys.stderr)
    kept = f", kept {len(report.kept)} finished earlier" if report.kept else ""
    print(f"wrote {len(report.written)} pair(s) ({', '.join(formats)}) to {report.out_dir}{kept}"
          f"; skipped {len(report.skipped)}")
    return 1 if report.skipped else 0
