#!/usr/bin/env bash
# Reproduces the learned-backbone weights drjax ships (drjax/backbones/weights/) from nothing:
# renders the synthetic training set, trains DrStereo with configs/backbone_synthetic.py,
# scores it on the demo's held-out split beside SGBM (and the Middlebury scenes when
# shared/data/middlebury-v2 is beside the checkout), and writes the weights with their manifest.
# Interrupted? Run the same command again: training resumes from its latest checkpoint.
#
#   bash launch/train_backbone.sh [WORKDIR] [--config.key=value ...]
set -euo pipefail
cd "$(dirname "$0")/.."
workdir="${1:-runs/backbone_synthetic}"
shift || true
out="${DRJAX_WEIGHTS_OUT:-drjax/backbones/weights}"
started=$(date +%s)
drjax train --config configs/backbone_synthetic.py --workdir "$workdir" "$@"
trained=$(( $(date +%s) - started ))
middlebury=()
if [ -d ../shared/data/middlebury-v2 ]; then middlebury=(--middlebury ../shared/data/middlebury-v2); fi
drjax backbone evaluate --out "$workdir/evaluation" --backbone-checkpoint "$workdir" "${middlebury[@]}"
drjax backbone package --workdir "$workdir" --out "$out" \
  --evaluation "$workdir/evaluation/backbone_eval.json" --wall-seconds "$trained" \
  --command "bash launch/train_backbone.sh $workdir $*"
