#!/usr/bin/env bash
# Mean angular error (degrees) of every solver and model on the ten DiLiGenT objects (the
# benchmark's standard crops, README "Test data"), with all 96 lights and with 16 spread
# lights, as a user gets it from `rigd reconstruct OBJ --solver S --lights L`.
#   cargo build --release -p rigd && bash bench/diligent.sh [MODEL.onnx ...]
# The shipped model is the row "cnn"; each MODEL.onnx (its card beside it) adds rows named
# after the file. SUBSET=N adds rows for the network on interleaved subsets of N images;
# FLIPS=1 rows for the network averaged over the eight flips (`--flips`, eight times slower).
# DiLiGenT is the test set: measure on it, never tune on it. Prints a Markdown table.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-target/release}
DATA=${RIG_DATA_DIR:-../shared/data}/diligent-crop
OUT=${OUT:-/tmp/rig-diligent}
OBJECTS=(ball cat pot1 bear pot2 buddha goblet reading cow harvest)
[ -d "$DATA" ] || { echo "no DiLiGenT crops at $DATA (set RIG_DATA_DIR)" >&2; exit 1; }

# name|rigd arguments
ROWS=("ls|--solver ls" "robust|--solver robust" "cnn|--solver cnn")
[ -n "${SUBSET:-}" ] && ROWS+=("cnn subsets $SUBSET|--solver cnn --subset $SUBSET")
[ -n "${FLIPS:-}" ] && ROWS+=("cnn flips|--solver cnn --flips")
for m in "$@"; do
  ROWS+=("$(basename "$m" .onnx)|--solver cnn --model $m")
  [ -n "${SUBSET:-}" ] && ROWS+=("$(basename "$m" .onnx) subsets $SUBSET|--solver cnn --model $m --subset $SUBSET")
  [ -n "${FLIPS:-}" ] && ROWS+=("$(basename "$m" .onnx) flips|--solver cnn --model $m --flips")
done

printf '| solver (lights) |'; printf ' %s |' "${OBJECTS[@]}"; echo " avg |"
printf '|---'; printf '|---%.0s' "${OBJECTS[@]}"; echo "|---|"
for lights in all 16; do
  label=$([ "$lights" = all ] && echo 96 || echo "$lights")
  for r in "${ROWS[@]}"; do
    name=${r%%|*}
    read -r -a args <<< "${r#*|}"
    row="| $name ($label)"
    all=""
    for o in "${OBJECTS[@]}"; do
      log=$("$BIN/rigd" reconstruct "$DATA/${o}PNG" "${args[@]}" --lights "$lights" \
        --no-depth --out "$OUT/$o-${name// /-}-$label" 2>&1) || { echo "$o $name: $log" >&2; exit 1; }
      m=$(echo "$log" | sed -n 's/.*Normal_gt.npy: mean \([0-9.]*\) deg.*/\1/p')
      row="$row | $m"
      all="$all $m"
    done
    echo "$row | $(echo "$all" | awk '{ for (i = 1; i <= NF; i++) s += $i; printf "%.2f", s / NF }') |"
  done
done
