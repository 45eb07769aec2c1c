"""Reference values for tests/metrics_reference.rs, computed independently of our code.

Usage: metrics_reference.py CASES.json
CASES.json lists {"name", "pred", "gt", "tau", "emd"} with pred/gt paths to whitespace
"x y z" text files and emd null, "euclidean" or "sqeuclidean". Prints one JSON list with,
per case: nearest-distance metrics from scipy cKDTree (in float64 on the float32
coordinates), precision/recall/F-score at tau (strict d < tau) plus how many points lie within
a relative 1e-5 of tau (where float rounding may flip a comparison), and EMD from POT's exact
network simplex (ot.emd2, uniform weights).
"""

import json
import sys

import numpy as np
import ot
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist


def load(path):
    return np.loadtxt(path, dtype=np.float32, ndmin=2).astype(np.float64)


def case(c):
    p, g = load(c["pred"]), load(c["gt"])
    tau = float(c["tau"])
    d_pg, _ = cKDTree(g).query(p, k=1)  # Euclidean, each predicted point to G
    d_gp, _ = cKDTree(p).query(g, k=1)
    precision = float(np.mean(d_pg < tau))
    recall = float(np.mean(d_gp < tau))
    f = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    out = {
        "name": c["name"],
        "gt_to_pre": float(np.mean(d_gp**2)),
        "pre_to_gt": float(np.mean(d_pg**2)),
        "chamfer_l2": float(np.mean(d_gp**2) + np.mean(d_pg**2)),
        "chamfer_l1": float((np.mean(d_pg) + np.mean(d_gp)) / 2),
        "hausdorff": float(max(d_pg.max(), d_gp.max())),
        "precision": precision,
        "recall": recall,
        "f_score": f,
        "boundary_pred": int(np.sum(np.abs(d_pg - tau) <= 1e-5 * tau)),
        "boundary_gt": int(np.sum(np.abs(d_gp - tau) <= 1e-5 * tau)),
        "emd": None,
    }
    if c["emd"] is not None:
        metric = {"euclidean": "euclidean", "sqeuclidean": "sqeuclidean"}[c["emd"]]
        m = cdist(p, g, metric=metric)
        w = np.full(len(p), 1.0 / len(p))
        out["emd"] = float(ot.emd2(w, w, m, numItermax=10_000_000))
    return out


def main():
    with open(sys.argv[1]) as f:
        cases = json.load(f)
    json.dump([case(c) for c in cases], sys.stdout)


if __name__ == "__main__":
    main()
