#!/usr/bin/env python3
"""The README's table of the shipped models' accuracy in millimetres, from their eval.json:

    benches/readme_accuracy.py [MODELS_DIR]

Per family, at the part's real size: the default model on generated test parts turned by a
random rotation with 25 % cut toward a random direction (`so3_random_25`), beside copying the
scan's own points (the copy-observed baseline of the same scans), and the fixture-pose model
on PF-Net's canonical 25 % crop (`pfnet_25`). Each cell is the RMS distance of the predicted
points to the true missing surface / of that surface to the predicted points. The README holds
this output between its markers; tests/it/shipped_model.rs compares the two.
"""

import json
import pathlib
import sys

# Typical sizes of the generator's families (docs/synth.md), for a sense of scale.
SIZES = {
    "bogie_frame": "wheelbase 2.2–2.8 m",
    "bracket": "legs 100–220 mm",
    "car_body": "3–6 m long, 2.8–3.0 m wide",
    "coupler": "face 300–400 mm, shaft 0.6–1 m",
    "i_beam": "1–3 m long",
    "nose_cone": "2.5–4.5 m long",
    "t_joint": "seam 300–600 mm",
    "wheelset": "wheels Ø 840–960 mm, 1.36 m apart",
}


def rows(report, name):
    table = next(t for t in report["tables"] if t["name"] == name)
    answer = {r["family"]: r["mm"] for r in table["rows"]}
    copy = {r["family"]: r["mm"] for r in table["baseline"]}
    return answer, copy


def cell(mm):
    return f"{mm['pred_to_surface_rms']:.0f} / {mm['surface_to_pred_rms']:.0f}"


def main():
    models = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "models")
    turned, copy = rows(json.loads((models / "aranet-rail/eval.json").read_text()), "so3_random_25")
    fixture, _ = rows(json.loads((models / "aranet-rail-fixture/eval.json").read_text()), "pfnet_25")
    print("| family (size) | default, turned at random, 25 % cut | copying the scan | "
          "fixture-pose model, canonical 25 % crop |")
    print("|---|---:|---:|---:|")
    for family in sorted(SIZES) + ["all"]:
        label = f"{family} ({SIZES[family]})" if family in SIZES else "**all**"
        print(f"| {label} | {cell(turned[family])} | {cell(copy[family])} | {cell(fixture[family])} |")


if __name__ == "__main__":
    main()
