"""Prints bench/run.sh's results as a Markdown table: table.py RESULTS.jsonl THREADS."""

import json
import subprocess
import sys

rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
print(f"machine: {cpu}, {subprocess.check_output(['nproc']).decode().strip()} cores; threads {sys.argv[2]}")
for model in dict.fromkeys(r["model"] for r in rows):
    card = json.load(open(model.rsplit(".", 1)[0] + ".json"))
    print()
    print(f"model: {model} (profile {card.get('profile')}, width {card['config'].get('width')}, "
          f"{card.get('parameters')} parameters, sha256 {card['onnx_sha256'][:12]})")
    print()
    print("| images | region | solver s | ORT s | solver / ORT | native s | tract s | solver MiB | ORT MiB | tile |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    by = {}
    for r in rows:
        if r["model"] == model:
            by.setdefault((r["q"], r["size"]), {})[r["runtime"]] = r
    for (q, s), d in sorted(by.items()):
        v, o, n, t = (d.get(k) for k in ("native-solver", "onnxruntime", "native", "tract"))
        ratio = f"**{v['median_s'] / o['median_s']:.2f}**" if v and o else "-"
        sec = lambda r: f"{r['median_s']:.3f}" if r else "-"
        mib = lambda r: f"{r['peak_rss_mb']:.0f}" if r else "-"
        print(f"| {q} | {s}x{s} | {sec(v)} | {sec(o)} | {ratio} | {sec(n)} | {sec(t)} | {mib(v)} "
              f"| {mib(o)} | {v['tile'] if v else '-'} |")
