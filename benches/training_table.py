#!/usr/bin/env python3
"""The training comparison of BENCHMARKS.md from run directories of `aranet train` + `aranet eval`.

    python3 benches/training_table.py runs/aranet-rail runs/pfnet-rail ... > table.md

Each RUN needs RUN/eval/report.json, RUN/train_log.jsonl and RUN/weights.bpk. The first run is
the reference of the "vs first" column (ARaNet against the others). Standard library only.
"""

import json
import os
import sys


def load(run):
    with open(os.path.join(run, "eval", "report.json")) as f:
        report = json.load(f)
    steps, val = [], None
    with open(os.path.join(run, "train_log.jsonl")) as f:
        for line in f:
            entry = json.loads(line)
            if entry["type"] == "step":
                steps.append(entry["ms"])
            else:
                val = entry
    return {
        "name": os.path.basename(os.path.normpath(run)),
        "report": report,
        "steps": steps,
        "val": val,
        "mb": os.path.getsize(os.path.join(run, "weights.bpk")) / 1e6,
    }


def table1(report):
    """Table 1's rows in the scan's frame (what the service sees): the first table."""
    return [dict(r["scan"], family=r["family"]) for r in report["tables"][0]["rows"]]


def overall(report):
    return next(r for r in table1(report) if r["family"] == "all")


def sem(row):
    return f' ± {row["gt_to_pre_sem_x1000"]:.3f}'


def criterion(report, name):
    c = next(c for c in report["criteria"] if c["name"] == name)
    return f'{c["value"]:.4g} {"pass" if c["pass"] else "fail"}'


def main(runs):
    rows = [load(r) for r in runs]
    first = overall(rows[0]["report"])
    print(
        "| run | weights MB | epochs / steps | median s/step | val Gt→Pre (last epoch) | "
        "test Gt→Pre ×1000 | Pre→Gt ×1000 | F@0.01 | Gt→Pre vs first | "
        "CD 30–50 % (< 0.01) | degradation (< 0.15) | p95 ms (< 250) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        a = overall(r["report"])
        steps = r["steps"]
        print(
            f'| {r["name"]} | {r["mb"]:.1f} | {r["val"]["epoch"] + 1} / {len(steps)} | '
            f'{sorted(steps)[len(steps) // 2] / 1e3:.2f} | {r["val"]["val"]["gt_to_pre"]:.4f} | '
            f'{a["gt_to_pre_x1000"]:.3f}{sem(a)} | {a["pre_to_gt_x1000"]:.3f} | {a["f_score"][0]:.3f} | '
            f'{a["gt_to_pre_x1000"] / first["gt_to_pre_x1000"]:.2f}× | '
            f'{criterion(r["report"], "cd_at_30_50")} | {criterion(r["report"], "degradation")} | '
            f'{criterion(r["report"], "latency")} |'
        )
    families = [f["family"] for f in table1(rows[0]["report"])]
    print()
    print("Test Gt→Pre ×1000 per family (Table 1, the prediction against the missing region):")
    print()
    print("| family | " + " | ".join(r["name"] for r in rows) + " |")
    print("|---|" + "---:|" * len(rows))
    for fam in families:
        cells = []
        for r in rows:
            row = next(x for x in table1(r["report"]) if x["family"] == fam)
            cells.append(f'{row["gt_to_pre_x1000"]:.3f}')
        print(f"| {fam} | " + " | ".join(cells) + " |")
    print()
    print("Mean completed-cloud Chamfer-L2 over the resilience table, per pattern (10–50 %):")
    print()
    print("| pattern | " + " | ".join(r["name"] for r in rows) + " |")
    print("|---|" + "---:|" * len(rows))
    for kind in ["occlusion", "noise", "sparsity", "spatter", "combined"]:
        cells = []
        for r in rows:
            cd = [c["chamfer_l2"] for c in r["report"]["resilience"] if c["kind"] == kind]
            cells.append(f"{sum(cd) / len(cd):.5f}")
        print(f"| {kind} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
