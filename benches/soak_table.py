#!/usr/bin/env python3
"""BENCHMARKS.md's soak table from benches/soak.sh's output.

Usage: soak_table.py OUT_DIR   (reads loadtest.json, rss.csv, server.json, serve-flags.txt)

One row per step (a minute by default): throughput, latency percentiles, failures, and the server's RSS
(from /proc/PID/status, sampled every 5 s) over that minute. Then the trend: the least-squares
slope of RSS after the first step (warm-up: allocator pools and caches fill), and p50/p99 of
the first and last steps.
"""

import csv
import json
import pathlib
import sys


def slope(xs, ys):
    n = len(xs)
    if n < 2:
        return None
    mx, my = sum(xs) / n, sum(ys) / n
    var = sum((x - mx) ** 2 for x in xs)
    return None if var == 0 else sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / var


def main():
    root = pathlib.Path(sys.argv[1])
    report = json.loads((root / "loadtest.json").read_text())
    server = json.loads((root / "server.json").read_text())
    flags = (root / "serve-flags.txt").read_text().strip()
    with open(root / "rss.csv") as f:
        rss = [(int(r["elapsed_s"]), int(r["rss_kib"]) / 1024) for r in csv.DictReader(f)]
    steps = report["steps"]
    print(
        f"`{report['target']}`, `aranet serve {flags}`, {len(steps)} steps of {report['limits']['duration_s']:g} s at "
        f"{steps[0]['offered_rps']:g} req/s; server alive after load: "
        f"{'yes' if server['alive_after_load'] else 'NO'}, exit after SIGTERM "
        f"{server['exit_status']}, panics {server['panics']}.\n"
    )
    print("| step | scheduled | ok | req/s | p50 ms | p95 ms | p99 ms | max ms | other codes | RSS MiB min–max |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---|---|")
    t = 0.0
    for i, s in enumerate(steps, 1):
        window = [m for e, m in rss if t <= e < t + s["elapsed_s"]]
        t += s["elapsed_s"]
        lat = s["latency_ms"] or {}
        other = ", ".join(f"{c}: {n}" for c, n in s["codes"].items() if c not in ("200", "OK"))
        span = f"{min(window):.0f}–{max(window):.0f}" if window else "–"
        print(
            f"| {i} | {s['scheduled']} | {s['ok']} | {s['throughput_rps']:.1f} | "
            f"{lat.get('p50', 0):.1f} | {lat.get('p95', 0):.1f} | {lat.get('p99', 0):.1f} | "
            f"{lat.get('max', 0):.1f} | {other or '–'} | {span} |"
        )
    warm = steps[0]["elapsed_s"]
    after = [(e / 60, m) for e, m in rss if e >= warm]
    k = slope([e for e, _ in after], [m for _, m in after])
    first, last = steps[0]["latency_ms"] or {}, steps[-1]["latency_ms"] or {}
    print(
        f"\nRSS after the first step: {min(m for _, m in after):.0f}–{max(m for _, m in after):.0f} MiB, "
        f"slope {k:+.2f} MiB/min over {len(after)} samples; p50 {first.get('p50', 0):.1f} → "
        f"{last.get('p50', 0):.1f} ms, p99 {first.get('p99', 0):.1f} → {last.get('p99', 0):.1f} ms "
        f"(first → last step)."
    )


if __name__ == "__main__":
    main()
