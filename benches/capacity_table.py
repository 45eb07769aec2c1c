#!/usr/bin/env python3
"""BENCHMARKS.md's capacity tables from the reports of benches/capacity.sh.

Usage: capacity_table.py OUT_DIR   (reads OUT_DIR/CONFIG-PROTOCOL/{loadtest,server}.json)

Per protocol, one row per offered rate with every configuration side by side: throughput,
latency percentiles (open loop, from the intended send time), mean batch size and the share
refused (429 / RESOURCE_EXHAUSTED). Then, per run: the capacity (highest offered rate answered
in full with p99 within the 250 ms budget), the peak throughput, the failures that are neither
successes nor refusals (timeouts = hung requests, connection and transport errors, 5xx), and
whether the server survived and drained cleanly, and the CPU the server spent per answer
(its whole life, start-up included) beside the load generator's own. Last, the batch sizes the batcher formed.
"""

import json
import pathlib
import sys

BUDGET_MS = 250.0
REFUSED = {"429", "RESOURCE_EXHAUSTED"}
PROTOCOL_NAMES = {"rest": "REST", "grpc": "gRPC"}


def load_runs(root):
    runs = {}
    for report in sorted(root.glob("*/loadtest.json")):
        name, _, protocol = report.parent.name.rpartition("-")
        runs[(name, protocol)] = {
            "report": json.loads(report.read_text()),
            "server": json.loads((report.parent / "server.json").read_text()),
            "flags": (report.parent / "serve-flags.txt").read_text().strip(),
            "loadtest_cpu_s": loadtest_cpu(report.parent / "loadtest-cpu.txt"),
        }
    return runs


def loadtest_cpu(path):
    """User + system CPU seconds of the load generator (`/usr/bin/time -f '%U %S'`)."""
    if not path.exists():
        return None
    user, system = path.read_text().split()[-2:]
    return float(user) + float(system)


def refused(step):
    return sum(n for code, n in step["codes"].items() if code in REFUSED)


def failed(step):
    """Outcomes that are neither a success nor a refusal, by code."""
    ok_codes = {"200", "OK"}
    return {c: n for c, n in step["codes"].items() if c not in REFUSED | ok_codes}


def capacity(steps):
    """Highest offered rate answered in full (no refusal, no failure) with p99 ≤ budget."""
    good = [
        s["offered_rps"]
        for s in steps
        if s["ok"] == s["scheduled"] and s["latency_ms"] and s["latency_ms"]["p99"] <= BUDGET_MS
    ]
    return max(good, default=None)


def fmt(value, digits=1):
    return "–" if value is None else f"{value:.{digits}f}"


def protocol_table(runs, protocol, configs):
    rates = sorted({s["offered_rps"] for c in configs for s in runs[(c, protocol)]["report"]["steps"]})
    head = "| offered req/s |"
    rule = "|---:|"
    for c in configs:
        head += f" {c}: req/s | p50 ms | p95 ms | p99 ms | mean batch | refused |"
        rule += "---:|---:|---:|---:|---:|---:|"
    lines = [head, rule]
    for rate in rates:
        row = f"| {rate:g} |"
        for c in configs:
            step = next(s for s in runs[(c, protocol)]["report"]["steps"] if s["offered_rps"] == rate)
            lat = step["latency_ms"] or {}
            server = step.get("server") or {}
            share = 100.0 * refused(step) / max(step["scheduled"], 1)
            row += (
                f" {step['throughput_rps']:.1f} | {fmt(lat.get('p50'))} | {fmt(lat.get('p95'))} |"
                f" {fmt(lat.get('p99'))} | {fmt(server.get('mean_batch_size'), 2)} | {share:.0f} % |"
            )
        lines.append(row)
    return "\n".join(lines)


def summary_table(runs):
    lines = [
        "| run | serve flags | capacity req/s (p99 ≤ 250 ms, all answered) | peak req/s | "
        "refused | hung (timeout) | connection errors | other failures | RSS MiB (min–max) | "
        "server CPU ms per answer | load generator CPU s | alive after load | "
        "exit after SIGTERM | panics |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|---:|---:|---|---:|---:|",
    ]
    for (name, protocol), run in sorted(runs.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        steps = run["report"]["steps"]
        fails = {}
        for s in steps:
            for c, n in failed(s).items():
                fails[c] = fails.get(c, 0) + n
        hung = fails.pop("timeout", 0)
        conn = fails.pop("connect", 0) + fails.pop("transport", 0)
        other = ", ".join(f"{c}: {n}" for c, n in sorted(fails.items())) or "0"
        rss = [s["server"]["rss_mib"] for s in steps if s.get("server") and s["server"]["rss_mib"]]
        scheduled = sum(s["scheduled"] for s in steps)
        server = run["server"]
        answered = sum(s["ok"] for s in steps)
        cpu = server.get("cpu_s")
        per_answer = None if cpu is None or not answered else 1000.0 * cpu / answered
        lines.append(
            f"| {name} {PROTOCOL_NAMES.get(protocol, protocol)} | `{run['flags']}` | "
            f"{fmt(capacity(steps), 0)} | {max(s['throughput_rps'] for s in steps):.1f} | "
            f"{sum(refused(s) for s in steps)} of {scheduled} | {hung} | {conn} | {other} | "
            f"{fmt(min(rss, default=None), 0)}–{fmt(max(rss, default=None), 0)} | "
            f"{fmt(per_answer, 1)} | {fmt(run['loadtest_cpu_s'], 0)} | "
            f"{'yes' if server['alive_after_load'] else 'NO'} | {server['exit_status']} | "
            f"{server['panics']} |"
        )
    return "\n".join(lines)


def batch_table(runs, protocol, config):
    lines = [
        "| offered req/s | inference calls | mean batch | batch sizes (share of calls) |",
        "|---:|---:|---:|---|",
    ]
    for s in runs[(config, protocol)]["report"]["steps"]:
        server = s.get("server") or {}
        total = sum(b["batches"] for b in server.get("batch_sizes", [])) or 1
        parts = []
        for b in server.get("batch_sizes", []):
            lo, hi = b["from"], b["to"]
            size = f"{hi:g}" if hi == lo else (f"> {lo - 1:g}" if hi is None else f"{lo:g}–{hi:g}")
            parts.append(f"{size}: {100 * b['batches'] / total:.0f} %")
        lines.append(
            f"| {s['offered_rps']:g} | {server.get('batches', '–')} | "
            f"{fmt(server.get('mean_batch_size'), 2)} | {', '.join(parts)} |"
        )
    return "\n".join(lines)


def main():
    root = pathlib.Path(sys.argv[1])
    runs = load_runs(root)
    configs = sorted({c for c, _ in runs}, key=lambda c: (c != "batched", c))
    protocols = sorted({p for _, p in runs}, key=lambda p: (p != "rest", p))
    any_report = next(r["report"] for (_, p), r in sorted(runs.items()) if p == protocols[0])
    limits = any_report["limits"]
    print(
        f"{(root / 'cores.txt').read_text().strip()} cores; {limits['duration_s']:g} s per step, "
        f"timeout {limits['timeout_ms']} ms, at most {limits['max_inflight']} in flight; "
        f"REST body {any_report['body_bytes']} bytes (`{any_report['content_type']}`)."
    )
    for protocol in protocols:
        print(f"\n#### {PROTOCOL_NAMES.get(protocol, protocol)}\n")
        print(protocol_table(runs, protocol, [c for c in configs if (c, protocol) in runs]))
    print("\n#### Per run\n")
    print(summary_table(runs))
    for protocol in protocols:
        if ("batched", protocol) in runs:
            print(f"\n#### Batch sizes formed, batched {PROTOCOL_NAMES.get(protocol, protocol)}\n")
            print(batch_table(runs, protocol, "batched"))


if __name__ == "__main__":
    main()
