"""Reference timing for the EMD benchmark: POT's exact network simplex (ot.emd2, uniform
weights, Euclidean cost matrix from scipy cdist) on the inputs benches/metrics.rs writes
(target/bench-inputs/emd_<n>_{a,b}.f32, raw f32le xyz). Prints, per input, the EMD value and
the best / median time in ms of cost matrix + ot.emd2.

Usage: python benches/python/emd_ref.py [INPUT_DIR]   (default target/bench-inputs)
"""

import sys
import time
from pathlib import Path

import numpy as np
import ot
from scipy.spatial.distance import cdist

NAMES = ["emd_512", "emd_2048"]


def load(path):
    return np.fromfile(path, dtype="<f4").reshape(-1, 3).astype(np.float64)


def emd(a, b):
    w = np.full(len(a), 1.0 / len(a))
    return ot.emd2(w, w, cdist(a, b), numItermax=100_000_000)


def main():
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "target/bench-inputs")
    print("| input | POT ot.emd2 EMD | best / median ms |")
    print("|---|---|---|")
    for name in NAMES:
        a, b = load(root / f"{name}_a.f32"), load(root / f"{name}_b.f32")
        times, value = [], None
        for _ in range(5):
            t = time.perf_counter()
            value = emd(a, b)
            times.append(time.perf_counter() - t)
        print(f"| {name} | {value:.9f} | {min(times)*1e3:.1f} / {np.median(times)*1e3:.1f} |")


if __name__ == "__main__":
    main()
