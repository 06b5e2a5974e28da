#!/usr/bin/env bash
# Reproduces the recipe of the pretrained refiner drjax ships (drjax/models/weights/): every row
# of the stage table in configs/refiner_pretrain.py, in order, each
# `drjax train --config configs/refiner_pretrain.py:stage=N` in WORKDIR/stageN from the weights of
# stage N-1, on synthetic 192x384 scenes of the seed its row names, prepared through the learned
# backbone installed beside this script (`drjax prepare --backbone learned`). The scene seeds
# (2, 11, 13, 15, 16, 18, 19, 42, 48, 60) are none of the demo's (0) nor of the backbone's
# training stages (1, 5, 6, 7, 8, 10, 12, 14, 17, 20, 47, 53). Last, `drjax refiner package`
# writes the weights with their manifest.
#
# It reproduces the recipe, not the shipped weights: the shipped refiner's stages saw fifteen
# backbones in turn (stages 1-2 the backbone's stage-2 weights, stage 3 its stage-5 weights,
# stages 4-16 its stage-6, 7, 8, 10, 11, 12, 13, 14, 15, 16, 17, 19 and 20 weights; the
# manifest names each by its hash), while this script runs all sixteen on one backbone, so
# stages 3-7 reuse stage 2's data set (the same scenes through the same backbone).
# Interrupted? Run the same command again: the data sets are reused and each stage resumes from
# its latest checkpoint (every 250 steps); a finished stage is skipped.
#
#   bash launch/pretrain_refiner.sh [WORKDIR] [--config.key=value ...]   (overrides: the last stage)
set -euo pipefail
cd "$(dirname "$0")/.."
workdir="${1:-runs/refiner_pretrain}"
shift || true
out="${DRJAX_REFINER_WEIGHTS_OUT:-drjax/models/weights}"
table=configs/refiner_pretrain.py
mapfile -t rows < <("${PYTHON:-python3}" "$table")  # "STAGE new SEED PAIRS | STAGE reuse N"
last=$(( ${#rows[@]} - 1 ))
started=$(date +%s)
for i in "${!rows[@]}"; do
  read -r stage kind a b <<<"${rows[$i]}"
  data="$workdir/data$stage"
  if [ "$kind" = reuse ]; then
    data="$workdir/data$a"
  elif [ ! -f "$data/dataset_info.json" ]; then
    drjax prepare --source synthetic --backbone learned --data-dir "$data" \
      --num-examples "$b" --height 192 --width 384 --seed "$a" --overwrite
  fi
  args=(--config "$table:stage=$stage" --workdir "$workdir/stage$stage"
        --config.data.dir="$data")
  if [ "$i" -gt 0 ]; then
    read -r previous _ <<<"${rows[$((i - 1))]}"
    args+=(--config.train.init_from="$workdir/stage$previous")
  fi
  if [ "$i" -eq "$last" ]; then args+=("$@"); fi
  drjax train "${args[@]}"
done
trained=$(( $(date +%s) - started ))
read -r final _ <<<"${rows[$last]}"
drjax refiner package --workdir "$workdir/stage$final" --out "$out" --wall-seconds "$trained" \
  --command "bash launch/pretrain_refiner.sh $workdir $*"
