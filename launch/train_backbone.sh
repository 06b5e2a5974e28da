#!/usr/bin/env bash
# Reproduces the learned-backbone weights drjax ships (drjax/backbones/weights/) from nothing,
# in two stages:
#   1. configs/backbone_synthetic.py: DrStereo from random init, 9000 steps on 1000 pairs;
#   2. configs/backbone_synthetic_finetune.py: from stage 1's weights, 6000 steps on 2000 pairs.
# Then it scores the result on the demo's held-out split beside SGBM (and on the Middlebury
# scenes when shared/data/middlebury-v2 is beside the checkout) and writes the weights with
# their manifest. Interrupted? Run the same command again: each stage resumes from its latest
# checkpoint, and a finished stage only scores its held-out split again.
#
#   bash launch/train_backbone.sh [WORKDIR] [--config.key=value ...]   (overrides: stage 2)
set -euo pipefail
cd "$(dirname "$0")/.."
workdir="${1:-runs/backbone_synthetic}"
shift || true
out="${DRJAX_WEIGHTS_OUT:-drjax/backbones/weights}"
started=$(date +%s)
drjax train --config configs/backbone_synthetic.py --workdir "$workdir/stage1"
drjax train --config configs/backbone_synthetic_finetune.py --workdir "$workdir/stage2" \
  --config.train.init_from="$workdir/stage1" "$@"
trained=$(( $(date +%s) - started ))
middlebury=()
if [ -d ../shared/data/middlebury-v2 ]; then middlebury=(--middlebury ../shared/data/middlebury-v2); fi
drjax backbone evaluate --out "$workdir/evaluation" --backbone-checkpoint "$workdir/stage2" \
  "${middlebury[@]}"
drjax backbone package --workdir "$workdir/stage2" --out "$out" \
  --evaluation "$workdir/evaluation/backbone_eval.json" --wall-seconds "$trained" \
  --command "bash launch/train_backbone.sh $workdir $*"
