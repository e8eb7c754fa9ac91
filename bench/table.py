"""Prints bench/run.sh's results as a Markdown table: table.py RESULTS.jsonl MODEL.onnx THREADS."""

import json
import subprocess
import sys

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
