#!/usr/bin/env bash
# Build the PushAll-Onetime (PO) checkpoint shipped in pushwiper/checkpoints/po_dp/.
#
# 1. the Push-Wiper demonstration dataset of scripts/reproduce_checkpoint.sh (DEMO; the
#    script stops if it is missing),
# 2. the PO dataset: for every demo push, the global sweep synthesised for the *same*
#    mask by the pygame synthesis tool (python -m pushwiper.baselines.po_dataset),
# 3. the same diffusion policy and trainer as Push-Wiper (pushwiper train), with the
#    same flags and step count as the Push-Wiper checkpoint (2000 steps, batch 64,
#    seed 0, CPU, one thread),
# 4. the EMA weights + config copied into the package.
#
# Deterministic for the seeds below on the same machine and library versions.
# Usage: scripts/build_po_checkpoint.sh          (env: DEMO, WORK, PO_STEPS, SEED, THREADS)
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PY:-python}
DEMO=${DEMO:-outputs/pushwiper_dp/demos}  # the demos of scripts/reproduce_checkpoint.sh
WORK=${WORK:-outputs/po_build}
PO_STEPS=${PO_STEPS:-2000}
SEED=${SEED:-0}
THREADS=${THREADS:-1}
DEST=pushwiper/checkpoints/po_dp

if [ ! -f "$DEMO/meta/info.json" ]; then
  echo "no demonstrations in $DEMO: run scripts/reproduce_checkpoint.sh first" >&2
  exit 1
fi
"$PY" -m pushwiper.baselines.po_dataset "$DEMO" "$WORK/dataset" --no_progress
RESUME=()  # a run already in $WORK/train is resumed to its steps instead of refused
if [ -d "$WORK/train/last" ]; then RESUME=(--policy.path "$WORK/train"); fi
"$PY" -m pushwiper.cli train --dataset.root "$WORK/dataset" --output_dir "$WORK/train" \
  --steps "$PO_STEPS" --val_every 200 --batch_size 64 --seed "$SEED" --policy.device cpu --num_threads "$THREADS" --no_progress \
  ${RESUME[@]+"${RESUME[@]}"}
mkdir -p "$DEST"
cp "$WORK/train/last/pretrained_model/config.json" "$WORK/train/last/pretrained_model/model.safetensors" "$DEST/"
ls -l "$DEST"
