"""Times fpsample (PyPI) on the inputs `cargo bench -p aranet-geometry --bench fps` wrote, for BENCHMARKS.md.

Usage: .venv/bin/python benches/python/fps_ref.py [target/bench-inputs]
Prints one line per input size: the best and median of repeated runs in ms.
"""
import pathlib
import sys
import time

import fpsample
import numpy as np


def time_ms(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000)
    return min(times), float(np.median(times))


def main():
    root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "target/bench-inputs")
    for n in (2048, 16384, 1000000):
        pts = np.fromfile(root / f"fps_{n}.f32", dtype="<f4").reshape(-1, 3)
        repeats = 5 if n >= 1000000 else 20
        candidates = [
            ("bucket_fps_kdline h=7", lambda: fpsample.bucket_fps_kdline_sampling(pts, 2048, h=7, start_idx=0)),
            ("bucket_fps_kdtree", lambda: fpsample.bucket_fps_kdtree_sampling(pts, 2048, start_idx=0)),
        ]
        if n <= 16384:  # the non-bucket variant takes over a minute at 10^6 points
            candidates.append(
                ("fps_npdu_kdtree", lambda: fpsample.fps_npdu_kdtree_sampling(pts, 2048, start_idx=0))
            )
        for name, fn in candidates:
            best, med = time_ms(fn, repeats)
            print(f"fps 2048 of {n}\t{name}\tbest {best:.2f} ms\tmedian {med:.2f} ms")


if __name__ == "__main__":
    main()
