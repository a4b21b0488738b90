#!/usr/bin/env bash
# Rebuild the shipped diffusion-policy checkpoint from nothing (CPU, ~20 min on 2 cores):
#   1. collect the expert's demonstrations in the stain proxy (150 tasks, paper protocol)
#   2. train the policy (6x augmentation, EMA weights)
#   3. copy the checkpoint into the package
# Usage: scripts/reproduce_checkpoint.sh [WORK_DIR]   (default: outputs/pushwiper_dp)
set -euo pipefail
WORK=${1:-outputs/pushwiper_dp}
PY=${PYTHON:-python}
HERE=$(cd "$(dirname "$0")/.." && pwd)

"$PY" -m pushwiper.cli collect --output_dir "$WORK/demos" --tasks 150 --seed 0 --max_strokes 6
"$PY" -m pushwiper.cli train --dataset.root "$WORK/demos" --output_dir "$WORK/train" \
    --steps 2000 --batch_size 64 --seed 0 --policy.device cpu --num_threads 1
mkdir -p "$HERE/pushwiper/checkpoints/pushwiper_dp"
cp "$WORK/train/last/pretrained_model/config.json" "$WORK/train/last/pretrained_model/model.safetensors" \
    "$HERE/pushwiper/checkpoints/pushwiper_dp/"
echo "checkpoint written to $HERE/pushwiper/checkpoints/pushwiper_dp"
