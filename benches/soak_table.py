#!/usr/bin/env python3
"""BENCHMARKS.md's soak table from benches/soak.sh's output.

Usage: soak_table.py OUT_DIR   (reads loadtest.json, rss.csv, server.json, serve-flags.txt)

One row per step (a minute by default): throughput, latency percentiles, failures, the server's
mean queue wait and inference call (from its /metrics), the server's RSS (from /proc/PID/status,
sampled every 5 s) over that minute, and where the machine's two cores went in it: the server's
CPU, everything else's (the load generator included), and time stolen by the hypervisor, all in
cores; the kernel's direct-compaction stalls in it; and the longest pause of the whole machine
(pauses.csv: a real-time-priority probe's worst oversleep, when present). Then the trend: the least-squares slope of RSS after the first step (warm-up: allocator
pools and caches fill), and p50/p99 of the first and last steps.
"""

import csv
import json
import os
import pathlib
import sys

HZ = os.sysconf("SC_CLK_TCK")


def slope(xs, ys):
    n = len(xs)
    if n < 2:
        return None
    mx, my = sum(xs) / n, sum(ys) / n
    var = sum((x - mx) ** 2 for x in xs)
    return None if var == 0 else sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / var


def fmt(v):
    return "–" if v is None else f"{v:.1f}"


def main():
    root = pathlib.Path(sys.argv[1])
    report = json.loads((root / "loadtest.json").read_text())
    server = json.loads((root / "server.json").read_text())
    flags = (root / "serve-flags.txt").read_text().strip()
    with open(root / "rss.csv") as f:
        samples = [{k: int(v) for k, v in r.items()} for r in csv.DictReader(f)]
    rss = [(r["elapsed_s"], r["rss_kib"] / 1024) for r in samples]
    pauses = []
    if (root / "pauses.csv").exists():
        with open(root / "pauses.csv") as f:
            pauses = [(int(r["elapsed_s"]), float(r["worst_ms"])) for r in csv.DictReader(f)]
    steps = report["steps"]
    print(
        f"`{report['target']}`, `aranet serve {flags}`, {len(steps)} steps of {report['limits']['duration_s']:g} s at "
        f"{steps[0]['offered_rps']:g} req/s; server alive after load: "
        f"{'yes' if server['alive_after_load'] else 'NO'}, exit after SIGTERM "
        f"{server['exit_status']}, panics {server['panics']}.\n"
    )
    print(
        "| step | ok | req/s | p50 ms | p95 ms | p99 ms | max ms | other codes | queue ms | inference ms "
        "| RSS MiB min–max | server cores | other cores | steal cores | compaction stalls "
        "| machine pause ms |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---|---:|---:|---:|---:|---:|")
    t = 0.0
    for i, s in enumerate(steps, 1):
        inside = [r for r in samples if t <= r["elapsed_s"] < t + s["elapsed_s"]]
        paused = [w for e, w in pauses if t <= e < t + s["elapsed_s"]]
        t += s["elapsed_s"]
        window = [r["rss_kib"] / 1024 for r in inside]
        lat = s["latency_ms"] or {}
        other = ", ".join(f"{c}: {n}" for c, n in s["codes"].items() if c not in ("200", "OK"))
        span = f"{min(window):.0f}–{max(window):.0f}" if window else "–"
        means = (s.get("server") or {}).get("mean_stage_ms") or [None] * 4
        cores = ["–"] * 4
        if len(inside) >= 2:
            a, b = inside[0], inside[-1]
            wall = (b["elapsed_s"] - a["elapsed_s"]) * HZ
            own = b["server_ticks"] - a["server_ticks"]
            busy = b["busy_ticks"] - a["busy_ticks"]
            steal = b["steal_ticks"] - a["steal_ticks"]
            if wall:
                cores = [f"{x / wall:.2f}" for x in (own, busy - own, steal)]
                stalls = b.get("compact_stalls")
                cores.append("–" if stalls is None else str(stalls - a["compact_stalls"]))
        print(
            f"| {i} | {s['ok']} | {s['throughput_rps']:.1f} | "
            f"{lat.get('p50', 0):.1f} | {lat.get('p95', 0):.1f} | {lat.get('p99', 0):.1f} | "
            f"{lat.get('max', 0):.1f} | {other or '–'} | {fmt(means[0])} | {fmt(means[2])} | {span} | "
            f"{' | '.join(cores)} | {fmt(max(paused)) if paused else '–'} |"
        )
    warm = steps[0]["elapsed_s"]
    after = [(e / 60, m) for e, m in rss if e >= warm]
    k = slope([e for e, _ in after], [m for _, m in after])
    first, last = steps[0]["latency_ms"] or {}, steps[-1]["latency_ms"] or {}
    print(
        f"\nRSS after the first step: {min(m for _, m in after):.0f}–{max(m for _, m in after):.0f} MiB, "
        f"slope {'–' if k is None else format(k, '+.2f')} MiB/min over {len(after)} samples; p50 {first.get('p50', 0):.1f} → "
        f"{last.get('p50', 0):.1f} ms, p99 {first.get('p99', 0):.1f} → {last.get('p99', 0):.1f} ms "
        f"(first → last step)."
    )


if __name__ == "__main__":
    main()
