#!/usr/bin/env bash
# Rebuild the shipped diffusion-policy checkpoint from nothing (CPU, 2 cores):
#   1. collect the look-ahead teacher's demonstrations in the stain proxy (150 tasks of
#      the paper's mix, each from its own capture pose; ~15-25 min at --jobs 2)
#   2. train the policy (6x augmentation, EMA weights; 2,000 steps at one thread, 141-185 s
#      on 2-core machines, 726 s on a slower loaded one)
#   3. copy the checkpoint into the package, replacing the shipped one
#      (pushwiper/checkpoints/pushwiper_dp; `git checkout` restores it)
# Usage: scripts/reproduce_checkpoint.sh [WORK_DIR]   (default: outputs/pushwiper_dp)
# The PO checkpoint is built from the same demonstrations: scripts/build_po_checkpoint.sh
set -euo pipefail
case "${1:-}" in
    -h | --help)
        sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'
        exit 0
        ;;
    -*)
        echo "reproduce_checkpoint.sh: unknown option $1 (usage: scripts/reproduce_checkpoint.sh [WORK_DIR])" >&2
        exit 2
        ;;
esac
WORK=${1:-outputs/pushwiper_dp}
PY=${PYTHON:-python}
JOBS=${JOBS:-2}
HERE=$(cd "$(dirname "$0")/.." && pwd)

"$PY" -m pushwiper.cli collect --output_dir "$WORK/demos" --tasks 150 --seed 0 --max_strokes 12 \
    --teacher lookahead --capture varied --jobs "$JOBS" --no_progress
# a training run already in $WORK/train (killed midway, or finished) is resumed to its
# 2,000 steps (bit for bit what an uninterrupted run gives) instead of refused
RESUME=()
if [ -d "$WORK/train/last" ]; then RESUME=(--policy.path "$WORK/train"); fi
"$PY" -m pushwiper.cli train --dataset.root "$WORK/demos" --output_dir "$WORK/train" \
    --steps 2000 --batch_size 64 --seed 0 --policy.device cpu --num_threads 1 --no_progress \
    ${RESUME[@]+"${RESUME[@]}"}
mkdir -p "$HERE/pushwiper/checkpoints/pushwiper_dp"
cp "$WORK/train/last/pretrained_model/config.json" "$WORK/train/last/pretrained_model/model.safetensors" \
    "$HERE/pushwiper/checkpoints/pushwiper_dp/"
echo "checkpoint written to $HERE/pushwiper/checkpoints/pushwiper_dp"
