#!/usr/bin/env bash
# The `paper` profile end to end on one GPU: render the data with a prebuilt rig-sim, train
# the full MT-PS-CNN (width 128, M=5, N=3, K=L=3), export the ONNX and its card.
#
#   model/paper_gpu.sh RIG_SIM OUT_DIR            # one H100, 16 cores, no network: ~10 min
#   SMOKE=1 model/paper_gpu.sh RIG_SIM OUT_DIR    # the same path on the CPU in ~2 minutes
#
# Needs python3 with model/requirements.txt installed (a CUDA build of torch for the GPU).
# Writes OUT_DIR/mtpscnn.onnx, OUT_DIR/mtpscnn.json (the card), OUT_DIR/eval.json (DiLiGenT
# ball, when ../shared/data/diligent-ball is there), OUT_DIR/run/ (log.jsonl, checkpoints)
# and OUT_DIR/timings.txt. Budgets (seconds) can be changed through the environment.
set -euo pipefail

RIG_SIM=${1:?usage: paper_gpu.sh RIG_SIM OUT_DIR}
OUT=${2:?usage: paper_gpu.sh RIG_SIM OUT_DIR}
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
BALL=${BALL:-$HERE/../../shared/data/diligent-ball}
[ -d "$BALL" ] || BALL=$HERE/../shared/data/diligent-ball
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
DATA=${DATA:-$OUT/data}

if [ "${SMOKE:-0}" = 1 ]; then
  PROFILE=tiny; TRAIN_SAMPLES=${TRAIN_SAMPLES:-64}; VAL_SAMPLES=${VAL_SAMPLES:-16}
  TRAIN_MINUTES=${TRAIN_MINUTES:-0.5}; DEVICE=${DEVICE:-cpu}; SETS=16; EXTRA=(--steps 20 --epoch-steps 10)
else
  PROFILE=paper; TRAIN_SAMPLES=${TRAIN_SAMPLES:-30000}; VAL_SAMPLES=${VAL_SAMPLES:-500}
  TRAIN_MINUTES=${TRAIN_MINUTES:-6}; DEVICE=${DEVICE:-cuda}; SETS=all,16; EXTRA=()
fi
THREADS=${THREADS:-$(nproc)}
RIG_SIM_ARGS=${RIG_SIM_ARGS:---lights mixed}   # extra rig-sim dataset arguments (images 32, size 32 by default)
export PYTHONPATH=$HERE${PYTHONPATH:+:$PYTHONPATH}
T0=$(date +%s)
stamp() { echo "$1 $(( $(date +%s) - T0 ))s" | tee -a "$OUT/timings.txt"; }
: > "$OUT/timings.txt"

if [ "$DEVICE" = cuda ]; then
  python3 -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else "no CUDA device for torch")'
  nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee -a "$OUT/timings.txt" || true
fi

# 1. Data: training and validation sets from different seeds.
if [ ! -f "$DATA/train/dataset.json" ]; then
  # shellcheck disable=SC2086
  "$RIG_SIM" dataset --out "$DATA/train" --samples "$TRAIN_SAMPLES" --seed 1 $RIG_SIM_ARGS
fi
if [ ! -f "$DATA/val/dataset.json" ]; then
  # shellcheck disable=SC2086
  "$RIG_SIM" dataset --out "$DATA/val" --samples "$VAL_SAMPLES" --seed 2 $RIG_SIM_ARGS
fi
stamp rendered

# 2. Training within the time budget (the learning rate decays over it).
python3 -m mtpscnn.train --profile "$PROFILE" --data "$DATA/train" --val "$DATA/val" --run "$OUT/run" \
  --minutes "$TRAIN_MINUTES" --device "$DEVICE" --no-progress --log-every 50 "${EXTRA[@]}"
stamp trained

# 3. Evaluation on the DiLiGenT ball (CPU, ONNX Runtime) and export with the figures in the card.
python3 -m mtpscnn.export --checkpoint "$OUT/run/best.pt" --out "$OUT/mtpscnn.onnx" > /dev/null
if [ -d "$BALL" ]; then
  python3 -m mtpscnn.evaluate --model "$OUT/mtpscnn.onnx" --folder "$BALL" --threads "$THREADS" \
    --sets "$SETS" --json "$OUT/eval.json" > /dev/null
  python3 -m mtpscnn.export --checkpoint "$OUT/run/best.pt" --out "$OUT/mtpscnn.onnx" \
    --eval-json "$OUT/eval.json" > /dev/null
fi
stamp exported
cat "$OUT/mtpscnn.json"
