#!/usr/bin/env bash
# Inference time and peak memory of the shipped network: tract (daemon/benches/infer.rs)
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

mkdir -p bench/out
out=bench/out/results.jsonl
: > "$out"
cargo bench -p rigd --bench infer --no-run >&2
tract() { cargo bench -q -p rigd --bench infer -- --model "$model" --threads "$threads" --runs "$runs" "$@" 2>/dev/null; }

for q in 16 96; do
    for size in 128 256; do
        echo "q=$q size=$size" >&2
        tract --q "$q" --size "$size" | tee -a "$out" >&2
        python3 bench/ort_bench.py --model "$model" --q "$q" --size "$size" \
            --threads "$threads" --runs "$runs" | tee -a "$out" >&2
        tract --q "$q" --size "$size" --solver | tee -a "$out" >&2
    done
done

python3 - "$out" "$model" "$threads" <<'PY'
import json, platform, subprocess, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
card = json.load(open(sys.argv[2].rsplit(".", 1)[0] + ".json"))
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
print(f"model: {sys.argv[2]} (profile {card.get('profile')}, width {card['config'].get('width')}, "
      f"{card.get('parameters')} parameters, sha256 {card['onnx_sha256'][:12]})")
print(f"machine: {cpu}, {subprocess.check_output(['nproc']).decode().strip()} cores; threads {sys.argv[3]}")
print()
print("| images | region | tract s | ORT s | tract / ORT | tract MiB | ORT MiB | solver s | solver MiB | tile |")
print("|---|---|---|---|---|---|---|---|---|---|")
key = lambda r: (r["q"], r["size"])
by = {}
for r in rows:
    by.setdefault(key(r), {})[r["runtime"]] = r
for (q, s), d in sorted(by.items()):
    t, o, v = d.get("tract"), d.get("onnxruntime"), d.get("tract-solver")
    ratio = f"{t['median_s'] / o['median_s']:.2f}" if t and o else "-"
    f = lambda r, k: f"{r[k]:.3f}" if r and k.endswith("_s") else (f"{r[k]:.0f}" if r else "-")
    print(f"| {q} | {s}x{s} | {f(t,'median_s')} | {f(o,'median_s')} | {ratio} | {f(t,'peak_rss_mb')} "
          f"| {f(o,'peak_rss_mb')} | {f(v,'median_s')} | {f(v,'peak_rss_mb')} | {v['tile'] if v else '-'} |")
PY
