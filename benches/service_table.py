#!/usr/bin/env python3
"""BENCHMARKS.md's table of the service against its model, from benches/service_vs_model.sh.

Usage: service_table.py OUT_DIR   (reads OUT_DIR/bench-{served,whole}.json and
OUT_DIR/{rest-raw,grpc-raw,rest-json}/{loadtest,server}.json)

The model side: samples/s of `aranet bench --model` per batch size, the inference call alone
and the whole request short of the transport. The service side: per body, the peak answers/s
over the offered rates, the highest rate answered in full within p99 ≤ 250 ms, and the peak as a
share of both model-side throughputs at the largest batch.
"""

import json
import pathlib
import sys

BUDGET_MS = 250.0
BODIES = {"rest-raw": "REST, raw f32 body", "grpc-raw": "gRPC, raw f32 points",
          "rest-json": "REST, JSON body"}


def main(root):
    bench = {m: json.loads((root / f"bench-{m}.json").read_text()) for m in ("served", "whole")}
    served, whole = bench["served"], bench["whole"]
    stages = served["stages"]
    print(f"{served['cores']} cores ({served['cpu']}), {served['workers']} workers; "
          f"the scan has {stages['points']} points: pre-processing "
          f"{stages['preprocess_ms']['median']:.2f} ms, post-processing "
          f"{stages['postprocess_ms']['median']:.2f} ms (medians, one thread).\n")
    print("| batch | inference call: ms/sample | samples/s | whole request: ms/sample | samples/s |")
    print("|---:|---:|---:|---:|---:|")
    for s, w in zip(served["runs"], whole["runs"]):
        print(f"| {s['batch']} | {s['ms_per_sample']['median']:.2f} | "
              f"{s['throughput_samples_per_s']:.1f} | {w['ms_per_sample']['median']:.2f} | "
              f"{w['throughput_samples_per_s']:.1f} |")
    top_call = served["runs"][-1]["throughput_samples_per_s"]
    top_whole = whole["runs"][-1]["throughput_samples_per_s"]
    print()
    print("| body | peak answers/s | capacity req/s (p99 ≤ 250 ms, all answered) | "
          "p99 at peak ms | of the inference call | of the whole request | load generator CPU s |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for body, name in BODIES.items():
        d = root / body
        if not (d / "loadtest.json").exists():
            continue
        steps = json.loads((d / "loadtest.json").read_text())["steps"]
        peak = max(steps, key=lambda s: s["throughput_rps"])
        good = [s["offered_rps"] for s in steps if s["ok"] == s["scheduled"]
                and s["latency_ms"] and s["latency_ms"]["p99"] <= BUDGET_MS]
        cpu = (d / "loadtest-cpu.txt").read_text().split()[-2:]
        print(f"| {name} | {peak['throughput_rps']:.1f} | {max(good) if good else 0:.0f} | "
              f"{peak['latency_ms']['p99']:.1f} | {peak['throughput_rps'] / top_call * 100:.0f} % | "
              f"{peak['throughput_rps'] / top_whole * 100:.0f} % | "
              f"{float(cpu[0]) + float(cpu[1]):.1f} |")


if __name__ == "__main__":
    main(pathlib.Path(sys.argv[1]))
