#!/usr/bin/env bash
# Reproduces the pretrained refiner drjax ships (drjax/models/weights/) from nothing:
#   1. drjax prepare: 1200 synthetic 192x384 scenes of seed 2 through the shipped learned
#      backbone (scenes neither the demo, seed 0, nor the backbone's training, seed 1, uses);
#   2. drjax train --config configs/refiner_pretrain.py: the paper's refiner, 5000 steps;
#   3. drjax refiner package: the weights with their manifest.
# Interrupted? Run the same command again: the data set is reused and training resumes from
# its latest checkpoint (every 250 steps).
#
#   bash launch/pretrain_refiner.sh [WORKDIR] [--config.key=value ...]
set -euo pipefail
cd "$(dirname "$0")/.."
workdir="${1:-runs/refiner_pretrain}"
shift || true
out="${DRJAX_REFINER_WEIGHTS_OUT:-drjax/models/weights}"
data="$workdir/data"
if [ ! -f "$data/dataset_info.json" ]; then
  drjax prepare --source synthetic --backbone learned --data-dir "$data" \
    --num-examples 1200 --height 192 --width 384 --seed 2 --overwrite
fi
started=$(date +%s)
drjax train --config configs/refiner_pretrain.py --workdir "$workdir/train" \
  --config.data.dir="$data" "$@"
trained=$(( $(date +%s) - started ))
drjax refiner package --workdir "$workdir/train" --out "$out" --wall-seconds "$trained" \
  --command "bash launch/pretrain_refiner.sh $workdir $*"
