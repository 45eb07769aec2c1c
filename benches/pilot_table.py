"""Markdown tables comparing `aranet eval --dataset stream` reports of several runs (BENCHMARKS.md,
"Architectures at the pilot's budget"): per table the all-families Gt→Pre / Pre→Gt ×1000 ± s.e.
in the complete part's frame, the worst resilience Chamfer at 30–50 %, then the 25 % crop per
family.

    pilot_table.py NAME=REPORT.json [NAME=REPORT.json ...]
"""

import json
import sys


def rows(report, table):
    t = next(t for t in report["tables"] if t["name"] == table)
    return {r["family"]: r["part"] for r in t["rows"]}


def cell(r):
    return (f"{r['gt_to_pre_x1000']:.2f} ± {r['gt_to_pre_sem_x1000']:.2f} / "
            f"{r['pre_to_gt_x1000']:.1f} ± {r['pre_to_gt_sem_x1000']:.1f}")


def main():
    runs = [(a.split("=", 1)[0], json.load(open(a.split("=", 1)[1]))) for a in sys.argv[1:]]
    print("| run | 25 % crop | 50 % crop | mixed | worst resilience CD, 30–50 % | p95 ms |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, r in runs:
        worst = max(((c["chamfer_l2"], c["kind"], c["ratio"]) for c in r["resilience"]
                     if 0.29 <= c["ratio"] <= 0.51), default=None)
        w = "—" if worst is None else f"{worst[0]:.4f} ({worst[1]} {worst[2]:.0%})"
        print(f"| {name} | {cell(rows(r, 'pfnet_25')['all'])} | {cell(rows(r, 'pfnet_50')['all'])} "
              f"| {cell(rows(r, 'mixed')['all'])} | {w} | {r['latency']['p95_ms']:.1f} |")
    print()
    families = [f for f in rows(runs[0][1], "pfnet_25") if f != "all"]
    print("| family (25 % crop) | " + " | ".join(n for n, _ in runs) + " |")
    print("|---|" + "---:|" * len(runs))
    for f in families:
        print(f"| {f} | " + " | ".join(cell(rows(r, "pfnet_25")[f]) for _, r in runs) + " |")


if __name__ == "__main__":
    main()
