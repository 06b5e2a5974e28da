#!/usr/bin/env bash
# docs/YOUR_BACKBONE.md's worked sequence: your network's disparities on KITTI 2015 -> a data set
# -> the shipped refiner fine-tuned on it -> the paper's Table 2 protocol (k-fold) -> evaluation
# on the held-out pairs -> refined depth for new pairs. tests/test_your_backbone.py runs this file
# on tiny files in the same layout, so the guide, this script and drjax cannot drift apart.
#
#   KITTI=data_scene_flow DISP=my_net/kitti bash examples/your_backbone.sh
#
# KITTI: the KITTI 2015 root (training/image_2, image_3, disp_occ_0, calib_cam_to_cam; testing/).
# DISP:  your network's disparities, DISP/training/000000_10.png ... and DISP/testing/..., KITTI
#        16-bit PNG (value / 256 px, 0 = no estimate), or .npy / .pfm, at the images' resolution.
set -euo pipefail
KITTI=${KITTI:?set KITTI to the KITTI 2015 root}
DISP=${DISP:?set DISP to the folder of your network\'s disparities}
OUT=${OUT:-runs/your_backbone}
CONFIGS=${CONFIGS:-configs}
FOLDS=${FOLDS:-10}              # the paper's Table 2: 10 folds
STEPS=${STEPS:-1000}            # fine-tuning steps per fold
TRAIN_STEPS=${TRAIN_STEPS:-5000}
MAX_DISPARITY=${MAX_DISPARITY:-192}  # the largest disparity your network reports, px
EXTRA=${EXTRA:-}                # more config overrides, e.g. --config.train.batch_size=4

# 1. Your disparities + KITTI's images and sparse ground truth -> a prepared data set: 20 % held
#    out as the test split, the rest in $FOLDS folds. It prints what it matched.
drjax prepare --source kitti2015 --root "$KITTI" --backbone files --backbone-dir "$DISP/training" --max-disparity "$MAX_DISPARITY" --num-folds "$FOLDS" --test-fraction 0.2 --data-dir "$OUT/data"

# 2. Fine-tune the shipped refiner on the training split.
drjax train --config "$CONFIGS/kitti2015.py" --workdir "$OUT/train" --config.data.dir="$OUT/data" --config.train.steps="$TRAIN_STEPS" $EXTRA

# 3. Table 2: for each fold, fine-tune the shipped refiner on the other folds, score the fold;
#    kfold.md holds mean +- std over folds.
drjax kfold --checkpoint shipped --config "$CONFIGS/kitti2015.py" --data-dir "$OUT/data" --split train --folds "$FOLDS" --steps "$STEPS" --out "$OUT/kfold" $EXTRA

# 4. The fine-tuned refiner against your network on the held-out pairs.
drjax eval --checkpoint "$OUT/train" --data-dir "$OUT/data" --split test --out "$OUT/eval"

# 5. Refined depth for KITTI's test pairs, from your network's disparities.
drjax infer --checkpoint "$OUT/train" --left "$KITTI/testing/image_2/*_10.png" --right "$KITTI/testing/image_3/*_10.png" --calib "$KITTI/testing/calib_cam_to_cam/*.txt" --disparity "$DISP/testing/*_10.png" --out "$OUT/depth"
