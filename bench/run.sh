#!/usr/bin/env bash
# The CNN solver's time and peak memory against ONNX Runtime on the same ONNX file, the same
# region and the same threads, in one run:
#
#   bench/run.sh [--threads N] [--runs R] [--model PATH]... [--random-width W]... [--tract]
#
# - for each model (default: the shipped one; --random-width W adds an untrained width-W
#   network, exported with `python -m mtpscnn.export --random`, which needs torch), 16 and
#   96 images, 128x128 and 256x256 regions (width 128: 128x128 only; minutes otherwise):
#   - `native-solver`: the whole CNN solver (`Cnn::solve`: canonical order, `rms-v1`, crop,
#     tiles, the native executor, paste) on a Lambertian sphere inscribed in the region;
#   - `onnxruntime`: bench/ort_bench.py, the bare InferenceSession.run on the full region;
#   - `native`: the native executor alone on the full region (random inputs, full mask);
#   - with --tract, `tract` (tract's bare pass) as well;
# - one process per configuration, so the peak resident memory is that configuration's.
#
# Needs: pip install onnxruntime numpy. Writes bench/out/results.jsonl and prints a Markdown
# table: medians in seconds, the solver / ORT ratio, peak RSS in MiB, the machine.
set -euo pipefail
cd "$(dirname "$0")/.."

threads=$(nproc)
runs=5
models=()
widths=()
tract=0
while [ $# -gt 0 ]; do
    case "$1" in
        --threads) threads=$2; shift 2 ;;
        --runs) runs=$2; shift 2 ;;
        --model) models+=("$2"); shift 2 ;;
        --random-width) widths+=("$2"); shift 2 ;;
        --tract) tract=1; shift ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
[ ${#models[@]} -gt 0 ] || [ ${#widths[@]} -gt 0 ] || models=(model/weights/mtpscnn.onnx)
mkdir -p bench/out
for w in "${widths[@]}"; do
    dir=bench/out/random-w$w
    [ -f "$dir/mtpscnn.onnx" ] ||
        (cd model && python3 -m mtpscnn.export --random --width "$w" --out "../$dir/mtpscnn.onnx" >/dev/null)
    models+=("$dir/mtpscnn.onnx")
done

out=bench/out/results.jsonl
: > "$out"
cargo bench -p rig-solve --bench infer --no-run >&2
infer() { cargo bench -q -p rig-solve --bench infer -- --threads "$threads" --runs "$runs" "$@"; }
tag() { python3 -c 'import json,sys; r=json.loads(sys.stdin.read()); r["model"]=sys.argv[1]; print(json.dumps(r))' "$1"; }

for m in "${models[@]}"; do
    # cargo runs benches in the package folder: pass an absolute path.
    model=$(realpath "$m")
    width=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["config"]["width"])' "${model%.onnx}.json")
    sizes="128 256"
    [ "$width" -le 32 ] || sizes=128
    for q in 16 96; do
        for size in $sizes; do
            echo "$m: q=$q size=$size" >&2
            infer --model "$model" --q "$q" --size "$size" --solver | tag "$m" | tee -a "$out" >&2
            python3 bench/ort_bench.py --model "$model" --q "$q" --size "$size" \
                --threads "$threads" --runs "$runs" | tag "$m" | tee -a "$out" >&2
            infer --model "$model" --q "$q" --size "$size" | tag "$m" | tee -a "$out" >&2
            if [ "$tract" = 1 ]; then
                infer --model "$model" --q "$q" --size "$size" --executor tract | tag "$m" | tee -a "$out" >&2
            fi
        done
    done
done

python3 bench/table.py "$out" "$threads"
