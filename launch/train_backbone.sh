#!/usr/bin/env bash
# Reproduces the learned-backbone weights drjax ships (drjax/backbones/weights/) from nothing:
# every shipped row of the stage table in configs/backbone_synthetic.py, in order, each
# `drjax train --config configs/backbone_synthetic.py:stage=N` in WORKDIR/stageN from the weights
# of stage N-1, on the scenes its row names (rendered into the workdir, rendered once by this
# script from a new seed, 2 % held out, or an earlier stage's again; none is the demo's seed 0).
# Then it scores the result on the demo's held-out split beside SGBM (and on the Middlebury
# scenes when ../shared/data/middlebury-v2 is beside the checkout) and writes the weights with
# their manifest. Why each stage and what it measured: docs/HISTORY.md.
# A stage the table ships as a soup (SOUPS) trains its partner row too, from the same start,
# and ships the two mixed (`drjax backbone interpolate`).
# Interrupted? Run the same command again: each stage resumes from its latest checkpoint, and a
# finished stage only scores its held-out split again.
#
#   bash launch/train_backbone.sh [WORKDIR] [--config.key=value ...]   (overrides: the last stage)
set -euo pipefail
cd "$(dirname "$0")/.."
workdir="${1:-runs/backbone_synthetic}"
shift || true
out="${DRJAX_WEIGHTS_OUT:-drjax/backbones/weights}"
table=configs/backbone_synthetic.py
declare -A data  # stage -> the data set it trained on
scenes() {  # scenes() NAME KIND A B [WORLD [RICH_SHARE [CAMERA_MISMATCH]]]: data[NAME], rendered if new
  local name=$1 kind=$2 a=$3 b=$4 world=${5:-} mix=${6:-} cameras=${7:-}
  case "$kind" in
    auto) data[$name]="$workdir/stage$name/data" ;;  # config.data.auto_prepare renders it there
    new)
      if [ ! -f "$workdir/stage$name-data/dataset_info.json" ]; then
        drjax prepare --source synthetic --backbone sgbm --data-dir "$workdir/stage$name-data" \
          --num-examples "$b" --height 192 --width 384 --seed "$a" --test-fraction 0.02 \
          --world "${world:-classic}" ${mix:+--mix-fraction "$mix"} \
          ${cameras:+--camera-mismatch "$cameras"} --overwrite
      fi
      data[$name]="$workdir/stage$name-data" ;;
    stage) data[$name]="${data[$a]}" ;;
  esac
}
mapfile -t rows < <("${PYTHON:-python3}" "$table")  # "STAGE auto | stage N | new SEED PAIRS [WORLD [RICH_SHARE [CAMERA_MISMATCH]]]"
last=$(( ${#rows[@]} - 1 ))
started=$(date +%s)
for i in "${!rows[@]}"; do
  read -r stage kind a b world mix cameras <<<"${rows[$i]}"
  args=(--config "$table:stage=$stage" --workdir "$workdir/stage$stage")
  if [ "$i" -gt 0 ]; then
    read -r previous _ <<<"${rows[$((i - 1))]}"
    args+=(--config.train.init_from="$workdir/stage$previous")
  fi
  scenes "$stage" "$kind" "$a" "$b" "$world" "$mix" "$cameras"
  if [ "$kind" != auto ]; then args+=(--config.data.dir="${data[$stage]}"); fi
  if [ "$i" -eq "$last" ]; then args+=("$@"); fi
  drjax train "${args[@]}"
done
read -r final _ <<<"${rows[$last]}"
weights="$workdir/stage$final"
soup=$("${PYTHON:-python3}" "$table" soup "$final")  # "PARTNER ALPHA SCENES..." or nothing
if [ -n "$soup" ]; then  # the partner trains from the last stage's start, then the two are mixed
  read -r partner alpha kind a b world mix cameras <<<"$soup"
  read -r previous _ <<<"${rows[$((last - 1))]}"
  scenes "$partner" "$kind" "$a" "$b" "$world" "$mix" "$cameras"
  drjax train --config "$table:stage=$partner" --workdir "$workdir/stage$partner" \
    --config.train.init_from="$workdir/stage$previous" --config.data.dir="${data[$partner]}"
  drjax backbone package --workdir "$workdir/stage$partner" --out "$workdir/stage$partner-weights"
  drjax backbone package --workdir "$workdir/stage$final" --out "$workdir/stage$final-weights" \
    --stage "$final" --stage-config "$table:stage=$final" --wall-seconds $(( $(date +%s) - started ))
  drjax backbone interpolate --start "$workdir/stage$partner-weights" \
    --end "$workdir/stage$final-weights" --alpha "$alpha" --out "$workdir/soup"
  weights="$workdir/soup"
fi
trained=$(( $(date +%s) - started ))
middlebury=()
if [ -d ../shared/data/middlebury-v2 ]; then middlebury=(--middlebury ../shared/data/middlebury-v2); fi
drjax backbone evaluate --out "$workdir/evaluation" --backbone-checkpoint "$weights" \
  "${middlebury[@]}"
if [ -n "$soup" ]; then
  drjax backbone interpolate --start "$workdir/stage$partner-weights" \
    --end "$workdir/stage$final-weights" --alpha "$alpha" --out "$out" --stage "$final" \
    --stage-config "$table:stage=$final" --evaluation "$workdir/evaluation/backbone_eval.json" \
    --command "bash launch/train_backbone.sh $workdir $*"
else
  drjax backbone package --workdir "$workdir/stage$final" --out "$out" \
    --evaluation "$workdir/evaluation/backbone_eval.json" --wall-seconds "$trained" \
    --command "bash launch/train_backbone.sh $workdir $*"
fi
