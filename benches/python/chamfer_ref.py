"""Reference timing for the Chamfer benchmark: scipy cKDTree on the inputs benches/metrics.rs
writes (target/bench-inputs/<name>_{a,b}.f32, raw f32le xyz).

One timed run = build a tree on each cloud + query each cloud against the other (k=1) + the
means, i.e. the same work as NearestDistances::compute(..).metrics(..). Prints a markdown row
per input: best and median of the repeats, in ms, for workers=1 and workers=-1.

Usage: python benches/python/chamfer_ref.py [INPUT_DIR]   (default target/bench-inputs)
"""

import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

NAMES = ["chamfer_2048x512", "chamfer_2048x2048", "chamfer_100000x100000"]


def load(path):
    return np.fromfile(path, dtype="<f4").reshape(-1, 3).astype(np.float64)


def chamfer(a, b, workers):
    ta, tb = cKDTree(a), cKDTree(b)
    d_ab, _ = tb.query(a, k=1, workers=workers)
    d_ba, _ = ta.query(b, k=1, workers=workers)
    return np.mean(d_ab**2) + np.mean(d_ba**2), (np.mean(d_ab) + np.mean(d_ba)) / 2


def timed(f, min_time=2.0, min_reps=5):
    times, start = [], time.perf_counter()
    while len(times) < min_reps or time.perf_counter() - start < min_time:
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return min(times) * 1e3, float(np.median(times)) * 1e3


def main():
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "target/bench-inputs")
    print("| input | scipy workers=1 best / median ms | scipy workers=-1 best / median ms |")
    print("|---|---|---|")
    for name in NAMES:
        a, b = load(root / f"{name}_a.f32"), load(root / f"{name}_b.f32")
        row = [f"{best:.3f} / {med:.3f}" for best, med in
               (timed(lambda w=w: chamfer(a, b, w)) for w in (1, -1))]
        print(f"| {name} | {row[0]} | {row[1]} |")


if __name__ == "__main__":
    main()
