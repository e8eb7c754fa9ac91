#!/usr/bin/env bash
# Mean angular error (degrees) of each solver on rig-sim scenes as the simulated rig sees them:
# rig16's near LEDs (directions quoted at the target point), 96 x 96, the mv12 sensor.
#   cargo build --release -p rigd -p rig-sim && bash bench/scenes.sh [--model M.onnx]
# Prints a Markdown table; the renders go to ${OUT:-/tmp/rig-scenes}.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release}
OUT=${OUT:-/tmp/rig-scenes}
MODEL=(); [ "${1:-}" = --model ] && MODEL=(--model "$2")
echo "| scene | least squares | robust | cnn |"
echo "|---|---|---|---|"
for sc in lathe steel-plate composed dark-blobby sphere lambertian-sphere blobby bowl relief; do
  d=$OUT/$sc
  "$BIN/rig-sim" render --scene "$sc" --lights rig16 --size 96 --sensor mv12 --out "$d" >/dev/null
  row="| \`$sc\`"
  for s in ls robust cnn; do
    m=$("$BIN/rigd" reconstruct "$d" --solver "$s" "${MODEL[@]}" --out "$d-$s" 2>&1 |
      sed -n 's/.*mean \([0-9.]*\) deg.*/\1/p')
    row="$row | ${m:-?}"
  done
  echo "$row |"
done
