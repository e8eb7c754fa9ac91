#!/usr/bin/env bash
# Inference time and peak memory of the shipped network: tract (solve/benches/infer.rs)
# against ONNX Runtime (bench/ort_bench.py) on the same ONNX file with the same threads,
# for 16 and 96 images at 128x128 and 256x256, plus tract through the whole CNN solver.
#
#   bench/run.sh [--threads N] [--runs R] [--model PATH]     (needs: pip install onnxruntime numpy)
#
# Writes bench/out/results.jsonl and prints a Markdown table (median seconds; peak RSS MiB).
set -euo pipefail
cd "$(dirname "$0")/.."

threads=$(nproc)
runs=5
model=model/weights/mtpscnn.onnx
while [ $# -gt 0 ]; do
    case "$1" in
        --threads) threads=$2; shift 2 ;;
        --runs) runs=$2; shift 2 ;;
        --model) model=$2; shift 2 ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done

# cargo runs benches in the package folder: pass an absolute path.
model=$(realpath "$model")
mkdir -p bench/out
out=bench/out/results.jsonl
: > "$out"
cargo bench -p rig-solve --bench infer --no-run >&2
tract() { cargo bench -q -p rig-solve --bench infer -- --model "$model" --threads "$threads" --runs "$runs" "$@"; }

for q in 16 96; do
    for size in 128 256; do
        echo "q=$q size=$size" >&2
        tract --q "$q" --size "$size" | tee -a "$out" >&2
        python3 bench/ort_bench.py --model "$model" --q "$q" --size "$size" \
            --threads "$threads" --runs "$runs" | tee -a "$out" >&2
        tract --q "$q" --size "$size" --solver | tee -a "$out" >&2
    done
done

python3 bench/table.py "$out" "$model" "$threads"
