#!/usr/bin/env bash
# Reproduces the pretrained refiner drjax ships (drjax/models/weights/) from nothing:
#   1. drjax prepare: 1200 synthetic 192x384 scenes of seed 2 through the shipped learned
#      backbone (scenes neither the demo, seed 0, nor the backbone's training, seed 1, uses);
#   2. stage 1, configs/refiner_pretrain.py: the paper's refiner, 5000 steps from random weights;
#   3. drjax prepare: 2400 scenes of the same seed (the first 1200 are stage 1's);
#   4. stage 2, configs/refiner_pretrain_finetune.py: 4000 steps from stage 1's weights;
#   5. stage 3, the same config: 3000 steps at peak 2.5e-4 from stage 2's weights;
#   6. stage 4, the same config: 1200 steps at peak 2.5e-4 from stage 3's weights;
#   7. stages 5, 6 and 7, the same config: 1200 steps at peak 2.5e-4 each, from the stage before;
#   8. drjax prepare: 2400 new scenes of seed 11 through the same backbone;
#   9. stage 8, the same config: 1200 steps at peak 2.5e-4 on them, from stage 7's weights;
#  10. drjax prepare: 2400 new scenes of seed 13; stage 9, the same config and steps on them;
#  11. drjax prepare: 800 new scenes of seed 15; stage 10, the same config, 400 steps on them;
#  12. drjax prepare: 800 new scenes of seed 16; stage 11, the same config, 400 steps on them;
#  13. drjax prepare: 800 new scenes of seed 18; stage 12, the same config, 400 steps on them;
#  14. drjax prepare: 800 new scenes of seed 19; stage 13, the same config, 400 steps on them;
#  15. drjax prepare: 800 new scenes of seed 42; stage 14, the same config, 400 steps on them;
#  16. drjax prepare: 800 new scenes of seed 48; stage 15, the same config, 400 steps on them;
#  17. drjax prepare: 800 new scenes of seed 60; stage 16, the same config, 400 steps on them;
#  18. drjax refiner package: the weights with their manifest.
# The shipped refiner's stages saw fifteen backbones in turn: stages 1-2 the backbone's stage-2
# weights, stage 3 its stage-5 weights, stages 4-16 its stage-6, 7, 8, 10, 11, 12, 13, 14, 15,
# 16, 17, 19 and 20 weights (stage 20: the shipped ones; the earlier ones are in git history).
# This script runs all sixteen on the backbone installed beside it, so stages 3-7 reuse stage
# 2's data set (the same scenes through the same backbone); stages 8-16 add new scenes.
# Interrupted? Run the same command again: the data sets are reused and each stage resumes from
# its latest checkpoint (every 250 steps); a finished stage is skipped.
#
#   bash launch/pretrain_refiner.sh [WORKDIR] [--config.key=value ...]   (overrides: stage 16)
set -euo pipefail
cd "$(dirname "$0")/.."
workdir="${1:-runs/refiner_pretrain}"
shift || true
out="${DRJAX_REFINER_WEIGHTS_OUT:-drjax/models/weights}"
prepare() {  # DATA_DIR NUM_EXAMPLES SEED
  if [ ! -f "$1/dataset_info.json" ]; then
    drjax prepare --source synthetic --backbone learned --data-dir "$1" \
      --num-examples "$2" --height 192 --width 384 --seed "$3" --overwrite
  fi
}
started=$(date +%s)
prepare "$workdir/data" 1200 2
drjax train --config configs/refiner_pretrain.py --workdir "$workdir/train" \
  --config.data.dir="$workdir/data"
prepare "$workdir/data2" 2400 2
drjax train --config configs/refiner_pretrain_finetune.py --workdir "$workdir/stage2" \
  --config.data.dir="$workdir/data2" --config.train.init_from="$workdir/train"
drjax train --config configs/refiner_pretrain_finetune.py --workdir "$workdir/stage3" \
  --config.data.dir="$workdir/data2" --config.train.init_from="$workdir/stage2" \
  --config.train.steps=3000 --config.train.learning_rate=2.5e-4
for stage in 4 5 6 7; do  # one per new backbone
  drjax train --config configs/refiner_pretrain_finetune.py --workdir "$workdir/stage$stage" \
    --config.data.dir="$workdir/data2" --config.train.init_from="$workdir/stage$((stage - 1))" \
    --config.train.steps=1200 --config.train.learning_rate=2.5e-4
done
new_scenes_stage() {  # STAGE NUM_EXAMPLES SEED STEPS [OVERRIDES]: new scenes, then a fine-tune
  prepare "$workdir/data$1" "$2" "$3"
  drjax train --config configs/refiner_pretrain_finetune.py --workdir "$workdir/stage$1" \
    --config.data.dir="$workdir/data$1" --config.train.init_from="$workdir/stage$(($1 - 1))" \
    --config.train.steps="$4" --config.train.learning_rate=2.5e-4 "${@:5}"
}
new_scenes_stage 8 2400 11 1200
new_scenes_stage 9 2400 13 1200
new_scenes_stage 10 800 15 400
new_scenes_stage 11 800 16 400
new_scenes_stage 12 800 18 400
new_scenes_stage 13 800 19 400
new_scenes_stage 14 800 42 400
new_scenes_stage 15 800 48 400
new_scenes_stage 16 800 60 400 "$@"
trained=$(( $(date +%s) - started ))
drjax refiner package --workdir "$workdir/stage16" --out "$out" --wall-seconds "$trained" \
  --command "bash launch/pretrain_refiner.sh $workdir $*"
