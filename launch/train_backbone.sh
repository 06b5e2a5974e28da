#!/usr/bin/env bash
# Reproduces the learned-backbone weights drjax ships (drjax/backbones/weights/) from nothing,
# in twenty stages (none on the demo's scenes, seed 0):
#   1. configs/backbone_synthetic.py: DrStereo from random init, 9000 steps on 1000 pairs;
#   2. configs/backbone_synthetic_finetune.py: from stage 1's weights, 6000 steps on 2000 pairs;
#   3. the same config on 4000 pairs, 2000 steps at peak 2.5e-4;
#   4. stage 3 grown with in-view channels (configs/backbone_synthetic_inview.py), 1500 steps at
#      2.5e-4 on stage 3's pairs;
#   5. configs/backbone_synthetic_inview.py: 6000 steps at 5e-4 on the same pairs (seed 1);
#   6. configs/backbone_synthetic_fresh_scenes.py: 7000 steps at 3e-4 on 8000 new pairs of seed 5;
#   7. configs/backbone_synthetic_fresh_scenes_2.py: 7000 steps at 2e-4 on 8000 new pairs of seed 6;
#   8. configs/backbone_synthetic_fresh_scenes_3.py: 4000 steps at 1.5e-4 on 8000 new pairs of
#      seed 7;
#   9. stage 8 grown with the context refinement (configs/backbone_synthetic_context.py), 6000
#      steps at 2.5e-4 on 8000 new pairs of seed 8;
#  10. configs/backbone_synthetic_context_2.py: 3000 steps at 1e-4 on stage 9's pairs, reshuffled;
#  11. configs/backbone_synthetic_out_of_view.py: 4500 steps at 1.5e-4 on 8000 new pairs of seed
#      10, the out-of-view pixels weighted 3x;
#  12. stage 11 grown with a stacked second hourglass (configs/backbone_synthetic_stacked.py),
#      6000 steps at 2.5e-4 on 8000 new pairs of seed 12;
#  13. configs/backbone_synthetic_stage13.py: 4500 more steps at 2e-4 on 8000 new pairs of
#      seed 14;
#  14. stage 13 grown with a full-resolution edge refinement (configs/backbone_synthetic_edge.py),
#      3000 steps at 2e-4 on stage 13's pairs;
#  15. configs/backbone_synthetic_stage15.py: 3000 more steps at 1.5e-4 on 8000 new pairs of
#      seed 17;
#  16. configs/backbone_synthetic_whole_images.py: 2000 steps at 1e-4 on stage 15's pairs, whole
#      192x384 images instead of crops;
#  17. configs/backbone_synthetic_whole_images_2.py: 2000 more steps of whole images at 1e-4 on
#      8000 new pairs of seed 20;
#  18. configs/backbone_synthetic_mode_window.py: 1200 steps of whole images at 1e-4 on stage
#      17's pairs, reshuffled, with the windowed soft-argmin (model.mode_window 3) on;
#  19. configs/backbone_synthetic_mode_window_2.py: 1200 more steps of it on 3000 new pairs of
#      seed 47;
#  20. configs/backbone_synthetic_mode_window_3.py: 2400 more steps of it on 4800 new pairs of
#      seed 53.
# Then it scores the result on the demo's held-out split beside SGBM (and on the Middlebury
# scenes when shared/data/middlebury-v2 is beside the checkout) and writes the weights with
# their manifest. Interrupted? Run the same command again: each stage resumes from its latest
# checkpoint, and a finished stage only scores its held-out split again.
#
#   bash launch/train_backbone.sh [WORKDIR] [--config.key=value ...]   (overrides: the last stage)
set -euo pipefail
cd "$(dirname "$0")/.."
workdir="${1:-runs/backbone_synthetic}"
shift || true
out="${DRJAX_WEIGHTS_OUT:-drjax/backbones/weights}"
fresh_scenes() {  # DATA_DIR SEED [COUNT]: COUNT (8000) new pairs, 2 % held out, rendered once
  if [ ! -f "$1/dataset_info.json" ]; then
    drjax prepare --source synthetic --backbone sgbm --data-dir "$1" \
      --num-examples "${3:-8000}" --height 192 --width 384 --seed "$2" --test-fraction 0.02 \
      --overwrite
  fi
}
started=$(date +%s)
drjax train --config configs/backbone_synthetic.py --workdir "$workdir/stage1"
drjax train --config configs/backbone_synthetic_finetune.py --workdir "$workdir/stage2" \
  --config.train.init_from="$workdir/stage1"
drjax train --config configs/backbone_synthetic_finetune.py --workdir "$workdir/stage3" \
  --config.train.init_from="$workdir/stage2" --config.data.auto_prepare.num_examples=4000 \
  --config.train.steps=2000 --config.train.learning_rate=2.5e-4 --config.train.warmup_steps=50
drjax train --config configs/backbone_synthetic_inview.py --workdir "$workdir/stage4" \
  --config.train.init_from="$workdir/stage3" --config.data.dir="$workdir/stage3/data" \
  --config.train.steps=1500 --config.train.learning_rate=2.5e-4 --config.train.warmup_steps=50
drjax train --config configs/backbone_synthetic_inview.py --workdir "$workdir/stage5" \
  --config.train.init_from="$workdir/stage4" --config.data.dir="$workdir/stage3/data"
stage() {  # STAGE CONFIG DATA_STAGE [OVERRIDES]: CONFIG from the stage before on DATA_STAGE's data
  drjax train --config "configs/$2.py" --workdir "$workdir/stage$1" \
    --config.train.init_from="$workdir/stage$(($1 - 1))" --config.data.dir="$workdir/stage$3-data" \
    "${@:4}"
}
fresh_stage() {  # STAGE SEED CONFIG: new scenes of SEED, then CONFIG from the stage before
  fresh_scenes "$workdir/stage$1-data" "$2"
  stage "$1" "$3" "$1"
}
fresh_stage 6 5 backbone_synthetic_fresh_scenes
fresh_stage 7 6 backbone_synthetic_fresh_scenes_2
fresh_stage 8 7 backbone_synthetic_fresh_scenes_3
fresh_stage 9 8 backbone_synthetic_context
stage 10 backbone_synthetic_context_2 9
fresh_stage 11 10 backbone_synthetic_out_of_view
fresh_stage 12 12 backbone_synthetic_stacked
fresh_stage 13 14 backbone_synthetic_stage13
stage 14 backbone_synthetic_edge 13
fresh_stage 15 17 backbone_synthetic_stage15
stage 16 backbone_synthetic_whole_images 15
fresh_stage 17 20 backbone_synthetic_whole_images_2
stage 18 backbone_synthetic_mode_window 17
fresh_scenes "$workdir/stage19-data" 47 3000
stage 19 backbone_synthetic_mode_window_2 19
fresh_scenes "$workdir/stage20-data" 53 4800
stage 20 backbone_synthetic_mode_window_3 20 "$@"
trained=$(( $(date +%s) - started ))
middlebury=()
if [ -d ../shared/data/middlebury-v2 ]; then middlebury=(--middlebury ../shared/data/middlebury-v2); fi
drjax backbone evaluate --out "$workdir/evaluation" --backbone-checkpoint "$workdir/stage20" \
  "${middlebury[@]}"
drjax backbone package --workdir "$workdir/stage20" --out "$out" \
  --evaluation "$workdir/evaluation/backbone_eval.json" --wall-seconds "$trained" \
  --command "bash launch/train_backbone.sh $workdir $*"
