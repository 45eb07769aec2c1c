#!/usr/bin/env python3
"""Prints the shipping criterion of `aranet eval` reports: the trainer's own selection measure,
the mean over the PF-Net 25 % and 50 % crops of Gt→Pre + Pre→Gt in the scan's frame (×1000),
beside the part-frame pairs and the I-beam's 25 % Pre→Gt (docs/STATUS.md, issue 14).

    benches/val_criterion.py EVAL_DIR_OR_REPORT [...]
"""

import json
import pathlib
import sys


def main():
    for arg in sys.argv[1:]:
        path = pathlib.Path(arg)
        report = json.loads((path / "report.json" if path.is_dir() else path).read_text())
        tables = {t["name"]: t for t in report["tables"]}

        def row(table, family="all"):
            return next(r for r in tables[table]["rows"] if r["family"] == family)

        scan = [row(t)["scan"] for t in ("pfnet_25", "pfnet_50")]
        criterion = sum(m["gt_to_pre_x1000"] + m["pre_to_gt_x1000"] for m in scan) / 2
        p25, p50 = row("pfnet_25")["part"], row("pfnet_50")["part"]
        beam = row("pfnet_25", "i_beam")["part"]["pre_to_gt_x1000"]
        print(f"{arg}: criterion {criterion:.2f}; part frame 25 % "
              f"{p25['gt_to_pre_x1000']:.2f} / {p25['pre_to_gt_x1000']:.2f}, 50 % "
              f"{p50['gt_to_pre_x1000']:.2f} / {p50['pre_to_gt_x1000']:.2f}; "
              f"i_beam 25 % Pre→Gt {beam:.1f}")


if __name__ == "__main__":
    main()
