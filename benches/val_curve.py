#!/usr/bin/env python3
"""Fits a run's validation curve and projects it: for each PF-Net-crop val metric of
`aranet train --stream` (train_log.jsonl epoch lines), least squares of

    v(t) = a + b · t^(−c)        (t = steps; c on a grid, a and b linear for each c)

on the log of the values, and prints the fit, its value at the given budgets and the steps at
which it would reach a target (never, when the target is below the fitted floor a).

    python3 benches/val_curve.py RUN/train_log.jsonl [--budgets 10000,25000,50000]
        [--targets gt_to_pre=6.1,pre_to_gt=7.7] [--from 1000]

Values are ×10⁻³ as the paper prints them. Needs numpy.
"""

import argparse
import json

import numpy as np


def load(path, start):
    rows = [json.loads(line) for line in open(path) if '"type":"epoch"' in line]
    rows = [r for r in rows if r["step"] >= start]
    series = {}
    for r in rows:
        for key in ("val_pfnet_25", "val_pfnet_50"):
            if key not in r:
                continue
            for metric in ("gt_to_pre", "pre_to_gt"):
                series.setdefault((key, metric), []).append((r["step"], 1e3 * r[key][metric]))
    return {k: np.array(v) for k, v in series.items()}


def fit(t, v):
    """The (a, b, c) of the best fit on log v, a ≥ 0."""
    best = None
    for c in np.linspace(0.05, 2.0, 196):
        x = t ** -c
        design = np.stack([np.ones_like(x), x], axis=1)
        (a, b), *_ = np.linalg.lstsq(design, v, rcond=None)
        if a < 0:
            a = 0.0
            b = float(np.dot(x, v) / np.dot(x, x))
        pred = a + b * x
        if np.any(pred <= 0):
            continue
        err = float(np.sum((np.log(pred) - np.log(v)) ** 2))
        if best is None or err < best[0]:
            best = (err, a, b, c)
    return best[1:]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("log")
    p.add_argument("--budgets", default="10000,25000,50000")
    p.add_argument("--targets", default="gt_to_pre=6.1,pre_to_gt=7.7")
    p.add_argument("--from", dest="start", type=int, default=1000)
    args = p.parse_args()
    budgets = [int(b) for b in args.budgets.split(",")]
    targets = dict((k, float(v)) for k, v in (kv.split("=") for kv in args.targets.split(",")))
    series = load(args.log, args.start)
    print("| crop | metric | points | last step | fit a + b·t^−c | " +
          " | ".join(f"at {b:,}" for b in budgets) + " | target | steps to target |")
    print("|---|---|---:|---:|---|" + "---:|" * len(budgets) + "---:|---:|")
    for (crop, metric), data in sorted(series.items()):
        t, v = data[:, 0], data[:, 1]
        a, b, c = fit(t, v)
        at = [a + b * x ** -c for x in budgets]
        target = targets.get(metric)
        if target is None:
            reach = "–"
        elif target <= a:
            reach = "never (floor above)"
        else:
            reach = f"{((target - a) / b) ** (-1 / c):,.0f}"
        print(f"| {crop} | {metric} | {len(t)} | {int(t[-1]):,} | {a:.2f} + {b:.1f}·t^−{c:.2f} | " +
              " | ".join(f"{x:.2f}" for x in at) + f" | {target if target else '–'} | {reach} |")


if __name__ == "__main__":
    main()
