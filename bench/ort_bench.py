"""ONNX Runtime on the same ONNX file and shapes as `solve/benches/infer.rs`; one JSON line.

    python3 bench/ort_bench.py --model model/weights/mtpscnn.onnx --q 16 --size 128 --threads 2

Run one configuration per process so that the peak resident memory is that configuration's.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

import numpy as np
import onnxruntime as ort


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--q", type=int, required=True)
    ap.add_argument("--size", type=int, required=True)
    ap.add_argument("--threads", type=int, required=True)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = a.threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(a.model, opts, providers=["CPUExecutionProvider"])

    rng = np.random.default_rng(42)
    q, s = a.q, a.size
    images = rng.random((1, q, 3, s, s), dtype=np.float32)
    az = rng.random(q) * 2 * np.pi
    z = 0.5 + 0.5 * rng.random(q)
    r = np.sqrt(1 - z * z)
    lights = np.stack([r * np.cos(az), r * np.sin(az), z], -1)[None].astype(np.float32)
    # Contract v2 takes a direction per pixel: the constant map of each frame's direction.
    if len(sess.get_inputs()[[i.name for i in sess.get_inputs()].index("lights")].shape) == 5:
        lights = np.ascontiguousarray(np.broadcast_to(lights[..., None, None], (1, q, 3, s, s)))
    mask = np.ones((1, 1, s, s), dtype=np.float32)
    feed = {"images": images, "lights": lights, "mask": mask}

    times = []
    first = 0.0
    for i in range(a.runs + 1):
        t = time.perf_counter()
        sess.run(["normals"], feed)
        dt = time.perf_counter() - t
        if i == 0:
            first = dt
        else:
            times.append(dt)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({
        "runtime": "onnxruntime", "version": ort.__version__, "q": q, "size": s,
        "threads": a.threads, "runs": a.runs, "median_s": round(statistics.median(times), 4),
        "min_s": round(min(times), 4), "first_s": round(first, 4), "peak_rss_mb": round(peak_mb, 1),
    }))


if __name__ == "__main__":
    main()
