#!/usr/bin/env python3
"""Writes a model directory's MODEL_CARD.md from the reports `aranet eval` and `aranet calibrate`
wrote for it, so every number in the card is one that was measured on the shipped weights.

    benches/model_card.py MODEL_DIR [--notes NOTES.json --val VAL_REPORT.json \
        --latency LATENCY_REPORT.json] [--out MODEL_DIR/MODEL_CARD.md]

Without them, the notes and the two reports are read from the model directory itself
(`card-notes.json`, `eval-val.json`, `eval-latency.json`, which benches/model_card.sh copies
there), so every card can be regenerated from its directory and compared with the one in git.

MODEL_DIR must hold eval.json (the test evaluation), calibration.json and model.toml; where it
also holds eval-single-view.json (`aranet eval --view ...`) and eval-real.json (`aranet eval
--dataset real`), their tables join the card's "As a scanner sees it". NOTES.json
holds the prose that only a person can write (what the pictures show, the run's plan, the
limits): keys `run`, `step`, `architecture` (the network in words), `config` (its training
config file), `plan`, `commands`, `pictures`, `hole_gate`, `limits` (list), `previous`
(the replaced model's figures for comparison; optional), `data` (a sentence on a mix other than
the default; optional), `role` (the card's opening words, where the model is not the
repository's default; optional) and `control` (what is known about the architecture
comparison). `built_by` in the notes stands for --built-by.
"""

import argparse
import json
import math
import pathlib
import re
import tomllib

TARGETS = (6.1, 7.7)  # the paper's ARaNet means on ShapeNet-Part, ×1000
# Why the I-beam's Pre→Gt stands out where it does.
BEAM = (" A prismatic beam cut at one end looks much\nlike a shorter whole beam: from the scan "
        "alone the model often cannot tell which end was cut.")


def family_table(rows, frame):
    out = ["| family | parts | Gt→Pre ×1000 | Pre→Gt ×1000 | F@0.01 | F@0.02 | F@0.05 |",
           "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        m = r[frame]
        cells = [f"{m['gt_to_pre_x1000']:.2f} ± {m['gt_to_pre_sem_x1000']:.2f}",
                 f"{m['pre_to_gt_x1000']:.2f} ± {m['pre_to_gt_sem_x1000']:.2f}"]
        cells += [f"{f:.3f}" for f in m["f_score"]]
        name, parts = r["family"], str(r["samples"])
        if name == "all":
            name, parts, cells = "**all**", f"**{parts}**", [f"**{c}**" for c in cells]
        out.append(f"| {name} | {parts} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def pair(row, frame):
    m = row[frame]
    return (f"{m['gt_to_pre_x1000']:.2f} ± {m['gt_to_pre_sem_x1000']:.2f} / "
            f"{m['pre_to_gt_x1000']:.2f} ± {m['pre_to_gt_sem_x1000']:.2f}")


def table(report, name):
    return next(t for t in report["tables"] if t["name"] == name)


def overall(t):
    return next(r for r in t["rows"] if r["family"] == "all")


def scanner_table(report, label, keep=lambda name: True):
    """One line per table of `report` whose name `keep` accepts: the answer against the
    copy-observed baseline (part frame, all rows), the millimetres and the quality interval;
    `label` names the rows' unit."""
    out = [f"| table | {label}s | Gt→Pre / Pre→Gt ×1000 | copy-observed | pred→surface RMS / p95 mm "
           "| surface→pred RMS / p95 mm | floor mm | interval holds | median width ×1000 |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for t in (t for t in report["tables"] if keep(t["name"])):
        r, b = overall(t), next(x for x in t["baseline"] if x["family"] == "all")
        mm, iv = r.get("mm"), r.get("interval")
        mm_cells = (f"{mm['pred_to_surface_rms']:.1f} / {mm['pred_to_surface_p95']:.1f} | "
                    f"{mm['surface_to_pred_rms']:.1f} / {mm['surface_to_pred_p95']:.1f} | "
                    f"{mm['floor_rms']:.{1 if mm['floor_rms'] >= 1 else 2}f}") if mm else "– | – | –"
        iv_cells = (f"{iv['coverage'] * 100:.0f} % | {iv['median_width_x1000']:.3f}"
                    if iv else "– | –")
        groups = len(t["rows"]) - 1
        out.append(f"| `{t['name']}` | {groups} | {pair(r, 'part')} | {pair(b, 'part')} | "
                   f"{mm_cells} | {iv_cells} |")
    width = next((t["constant_width_x1000"] for t in report["tables"]
                  if t.get("constant_width_x1000") is not None), None)
    if width is not None:
        out.append(f"\nThe constant interval's width ×1000: {width:.3f}.")
    return "\n".join(out)


def gap_table(t, label):
    """Per family (or source) of one table: the answer beside copy-observed (part frame), the
    predicted points' distance to the missing surface in mm, and the interval's coverage."""
    out = [f"| {label} | parts | Gt→Pre / Pre→Gt ×1000 | copy-observed | pred→surface RMS / p95 mm "
           "| interval holds |", "|---|---:|---:|---:|---:|---:|"]
    copy = {b["family"]: b for b in t["baseline"]}
    for r in t["rows"]:
        mm, iv = r.get("mm"), r.get("interval")
        mm_cell = f"{mm['pred_to_surface_rms']:.1f} / {mm['pred_to_surface_p95']:.1f}" if mm else "–"
        iv_cell = f"{iv['coverage'] * 100:.0f} %" if iv else "–"
        out.append(f"| {r['family']} | {r['samples']} | {pair(r, 'part')} | "
                   f"{pair(copy[r['family']], 'part')} | {mm_cell} | {iv_cell} |")
    return "\n".join(out)


def ratio_line(t):
    """The answer's part-frame Gt→Pre and Pre→Gt over copy-observed's, all rows of `t`."""
    r, b = overall(t)["part"], next(x for x in t["baseline"] if x["family"] == "all")["part"]
    return (f"Gt→Pre {r['gt_to_pre_x1000']:.1f} against copy-observed's {b['gt_to_pre_x1000']:.1f}, "
            f"Pre→Gt {r['pre_to_gt_x1000']:.1f} against {b['pre_to_gt_x1000']:.1f}")


def optional_report(model, name):
    path = model / name
    return json.loads(path.read_text()) if path.exists() else None


def scanner_section(model, test):
    """The card's "As a scanner sees it": every table of eval.json, then those of
    eval-single-view.json and eval-real.json where the model directory holds them."""
    names = [t["name"] for t in test["tables"]]
    turned = next((n for n in ("so3_random_25", "yaw_random_25") if n in names), None)
    out = ["## As a scanner sees it", "", """Every table in one line each: the answer's part-frame \
Gt→Pre / Pre→Gt (×1000, ± s.e.) beside the copy-observed baseline's (512 random scan points as \
the prediction, on the same scans), the predicted points' distance to the true missing surface in \
mm at the part's size (RMS / 95th percentile, and back; floor: the truth's own resolution), and \
how often the answer's `expected_gt_to_pre` interval held its true Gt→Pre, with its median \
width (docs/training.md "Evaluation"). Table names: pose (`canonical`, `yaw` about the \
generator's vertical axis, `so3` a random rotation), cut (`viewpoints` PF-Net's five, `random` \
toward a random direction), noise σ in scan radii, share cut; `pfnet_*` is canonical with \
PF-Net's viewpoints."""]
    if turned:
        a, t = table(test, "pfnet_25"), table(test, turned)
        gain = [copy_over_answer(x) for x in (a, t)]
        held = [overall(x).get("interval", {}).get("coverage") for x in (a, t)]
        out += ["", f"**The gap.** In the generator's pose (`pfnet_25`): {ratio_line(a)}. Turned "
                f"(`{turned}`): {ratio_line(t)}. Copy-observed's Gt→Pre over the answer's: "
                f"{gain[0]:.1f}× in the generator's pose, {gain[1]:.1f}× turned."
                + (f" The quality interval held the truth on {held[0] * 100:.0f} % of the first "
                   f"and {held[1] * 100:.0f} % of the second." if None not in held else "")]
    out += ["", f"Generated test parts (`eval.json`, {overall(test['tables'][0])['samples'] // 8} per "
            "family):", "", scanner_table(test, "familie")]
    if turned:
        out += ["", f"`{turned}` per family:", "", gap_table(table(test, turned), "family")]
    views = optional_report(model, "eval-single-view.json")
    if views:
        single = [t for t in views["tables"] if t["name"].startswith("single_view")]
        out += ["", f"Single views (`eval-single-view.json`, {overall(single[0])['samples'] // 8} "
                f"parts per family): {single[0]['caption'].split(':')[0]}; `single_view` the part "
                "alone, `_plane` on a support plane sent with the plane, `_plane_removed` the "
                "plane taken off by the service's `remove_plane` first. Scored against the surface "
                "hidden from the camera:", "",
                scanner_table(views, "familie", lambda n: n.startswith("single_view"))]
    real = optional_report(model, "eval-real.json")
    if real:
        out += ["", "Real third-party shapes never trained on (`eval-real.json`, `aranet eval "
                "--dataset real --split test`, the held-out sources of `data/real/fetch.py`; "
                f"{re.sub(r'[(][^,]*, ', '(', real['dataset'])}):", "", scanner_table(real, "source")]
        last = next((t for t in real["tables"] if t["name"] == "so3_random_25"), None)
        if last:
            out += ["", "`so3_random_25` per source:", "", gap_table(last, "source")]
    return "\n".join(out) + "\n"


def copy_over_answer(t):
    """How many times copy-observed's part-frame Gt→Pre is the answer's, all rows of `t`."""
    b = next(x for x in t["baseline"] if x["family"] == "all")
    return b["part"]["gt_to_pre_x1000"] / overall(t)["part"]["gt_to_pre_x1000"]


def served_paragraph(cal, vs_previous):
    """The served answer against the complete part, from a calibration fitted on a dataset's
    val split (`aranet calibrate --data`), which scores its test split; empty for one fitted on
    evaluation answers (their tables carry the interval's coverage instead)."""
    if "test_families" not in cal:
        return ""
    served = next(f for f in cal["test_families"] if f["family"] == "all")
    return f"""**Served answer** (`calibration.md`): the completed cloud against the complete part, Gt→Pre
×1000 over the {served['samples']} test scans of `aranet synth --per-family 50 --seed 0`: mean
{served['mean'] * 1000:.3f}{vs_previous}. `tests/it/shipped_model.rs` sends the first test scan of
each family through the server and checks its Gt→Pre is below max(1.5 × the family mean,
1.01 × the family max).
"""


def calibration_section(cal):
    """How `[calibration]` was fitted and how well it holds: on a dataset's val split with its
    test error (`aranet calibrate --data`), or on evaluation answers with each table's coverage
    and, with latents, the latent map's out-of-fold figures (`aranet calibrate --answers`)."""
    head = """## Calibration of `expected_gt_to_pre`

`[calibration]` in `model.toml` maps the four reference-free signals of an answer (seam gap,
density CV, missing-ratio estimate, coarse–fine consistency) to the expected Gt→Pre of that
answer: ln(Gt→Pre + 1e-5) linear in the signals (ridge least squares,
`crates/core/src/calibration.rs`), the interval from the 10th/90th percentiles of the fit's
residuals. """
    if "test_families" in cal:
        def cal_row(name, key):
            e = cal[key]
            return (f"| {name} | {'signals' if 'constant' not in key else 'constant interval'} | "
                    f"{e['median_abs_log_error']:.3f} | {e['median_relative_error'] * 100:.0f} % | "
                    f"{e['coverage'] * 100:.0f} % |")
        return head + f"""Fitted on the val split of `aranet synth --per-family 50 --seed 0`
({cal['calibration']['samples']:,} completions: each val part's dataset scan plus fresh
corruptions). Error on the test split:

| test scans | map | median abs ln error | median rel. error | interval coverage (target 80 %) |
|---|---|---:|---:|---:|
{cal_row(f"all {cal['test']['samples']:,} (dataset + re-corrupted)", 'test')}
{cal_row(f"all {cal['test_constant']['samples']:,}", 'test_constant')}
{cal_row(f"the {cal['test_dataset']['samples']} dataset scans", 'test_dataset')}
{cal_row(f"the {cal['test_dataset_constant']['samples']} dataset scans", 'test_dataset_constant')}
"""
    pct = lambda v: "–" if v is None or v != v else f"{v * 100:.0f} %"
    latent = cal["calibration"].get("latent_map") is not None
    text = head + f"""Fitted on {cal['calibration']['samples']:,} `aranet eval --answers` answers
on val parts (`aranet calibrate --answers`): the interval holds the truth on
{pct(cal['fitted']['coverage'])} of them (the constant interval {pct(cal['constant']['coverage'])},
width ×1000 {cal['constant_width'] * 1000:.2f})."""
    if latent:
        oof = cal.get("out_of_fold") or {}
        text += f""" With the latent map (the fused latent beside the signals, two ridge heads,
penalties chosen on 5 folds: `quality.failure_risk` is the second head's probability that the
answer is worse than the scan alone), out of fold the interval holds {pct(oof.get('coverage'))}
and the failure risk ranks the failures with AUROC
{cal.get('out_of_fold_failure_auroc', float('nan')):.3f}."""
    rows = ["", "| answers | table | n | holds | out of fold | median width ×1000 | constant holds "
            "| worse than copy | failure AUROC (out of fold) |", "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for t in cal["tables"]:
        auroc = t.get("out_of_fold_failure_auroc")
        rows.append(f"| {t['source']} | `{t['table']}` | {t['samples']} | {pct(t['coverage'])} | "
                    f"{pct(t.get('out_of_fold_coverage'))} | {t['median_width'] * 1000:.2f} | "
                    f"{pct(t['constant_coverage'])} | {t['worse_than_copy']} | "
                    f"{'–' if auroc is None or auroc != auroc else f'{auroc:.3f}'} |")
    return text + "\n" + "\n".join(rows) + "\n\nThe interval's coverage on test parts is in every table below.\n"


def resilience_table(cells):
    kinds = list(dict.fromkeys(c["kind"] for c in cells))
    ratios = sorted({c["ratio"] for c in cells})
    out = ["| pattern | " + " | ".join(f"{round(r * 100)} %" for r in ratios) + " |",
           "|---|" + "---:|" * len(ratios)]
    for k in kinds:
        row = []
        for r in ratios:
            c = next(c for c in cells if c["kind"] == k and c["ratio"] == r)
            row.append(f"{c['chamfer_l2']:.5f} / {c['floor_chamfer_l2']:.5f} "
                       f"({round(c['achieved_ratio'] * 100)} %)")
        out.append(f"| {k} | " + " | ".join(row) + " |")
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=pathlib.Path)
    ap.add_argument("--notes", type=pathlib.Path,
                    help="the card's prose (default: MODEL_DIR/card-notes.json)")
    ap.add_argument("--val", type=pathlib.Path,
                    help="the val evaluation's report (default: MODEL_DIR/eval-val.json)")
    ap.add_argument("--latency", type=pathlib.Path,
                    help="the latency run's report (default: MODEL_DIR/eval-latency.json)")
    ap.add_argument("--out", type=pathlib.Path)
    ap.add_argument("--built-by", help="the command that built the model directory")
    a = ap.parse_args()
    a.notes = a.notes or a.model / "card-notes.json"
    a.val = a.val or a.model / "eval-val.json"
    a.latency = a.latency or a.model / "eval-latency.json"
    notes = json.loads(a.notes.read_text())
    a.built_by = a.built_by or notes.get("built_by")
    test = json.loads((a.model / "eval.json").read_text())
    val = json.loads(a.val.read_text())
    latency = json.loads(a.latency.read_text())["latency"]
    cal = json.loads((a.model / "calibration.json").read_text())
    manifest = tomllib.loads((a.model / "model.toml").read_text())
    gen = manifest["generator"]
    weights = a.model / manifest["weights"]
    params = weights.stat().st_size / 4  # f32 weights plus a small header
    surface_k = manifest.get("surface_k", 0.0)

    p25, p50, mixed = (table(test, n) for n in ("pfnet_25", "pfnet_50", "mixed"))
    all25 = overall(p25)["part"]
    fam25 = [r for r in p25["rows"] if r["family"] != "all"]
    worst = max(fam25, key=lambda r: r["part"]["pre_to_gt_x1000"])
    others = [r["part"]["pre_to_gt_x1000"] for r in fam25 if r is not worst]
    criteria = {c["name"]: c for c in test["criteria"]}
    cd = criteria["cd_at_30_50"]
    degr = criteria["degradation"]
    high = [c for c in test["resilience"] if c["ratio"] >= 0.3 - 1e-9]
    worst_cell = max(high, key=lambda c: c["chamfer_l2"])
    by_ratio = {}
    for c in high:
        by_ratio.setdefault(round(c["ratio"] * 100), []).append(c)
    passing = [f"{r} %" for r, cs in sorted(by_ratio.items())
               if all(c["chamfer_l2"] < cd["limit"] for c in cs)]
    shipped_k = next(s for s in test["surface"] if math.isclose(s["k"], surface_k))
    frame_line = (", turned into the scan's principal frame (any pose; a `pose` / `up` hint "
                  "picks another frame)" if manifest.get("pose_frame") == "principal" else
                  ", in the scan's own axes")
    filter_note = ("the factor was\nchosen on val" if surface_k > 0
                   else "this model ships\nwithout the filter")
    previous = notes.get("previous")
    vs_previous = f" (the previous model: {previous})" if previous else ""
    criteria_line = (
        f"CD < {cd['limit']} at 30–50 % missing — **{'pass' if cd['pass'] else 'fail'}** (worst "
        f"{cd['value']:.4f}, {worst_cell['kind']} at {round(worst_cell['ratio'] * 100)} %; every "
        f"pattern passes at {', '.join(passing) if passing else 'no ratio'}); p95 end-to-end latency "
        f"< {criteria['latency']['limit']:.0f} ms — pass ({latency['p95_ms']:.1f} ms idle); "
        f"degradation (spread above the floor) < {degr['limit'] * 100:.0f} % — "
        f"**{'pass' if degr['pass'] else 'fail'}** ({degr['value']:.2f})")
    card = f"""# Model card: `{manifest['name']}`

<!-- Written by benches/model_card.py from eval.json, calibration.json and the run's notes. -->

{notes.get('role', 'The default model of `aranet serve --models models`')}: {notes['architecture']}
trained on synthetic rail-vehicle parts. It predicts the **missing region** of a partial scan
({gen['fine_points']} points); the service answers every point sent, then the prediction, in the
caller's units.

| | |
|---|---|
| architecture | `{manifest['arch']}` topology, `fine_channels = {gen['fine_channels']}` (`{notes['config']}`) |
| weights | `{manifest['weights']}`, {weights.stat().st_size / 1e6:.1f} MB f32 (≈ {params / 1e6:.1f} M parameters); {'a discriminator' if manifest.get('discriminator') else 'no discriminator (trained without the adversarial term), so answers carry no `plausibility` score'} |
| input | {' / '.join(str(s) for s in gen['point_scales'])}-point FPS pyramid of the scan, normalised to the scan's own unit sphere (`{manifest['input_mode']}` mode){frame_line} |
| output | {gen['fine_points']} points of the missing region; coarse {gen['coarse_points']} / medium {gen['medium_points']} levels inside |
| version | `{manifest['version']}` (step {notes['step']:,}) of run `{notes['run']}`; training data `{manifest['training_data_hash']}` |
| surface filter | `surface_k = {surface_k:g}`: {'chosen on val' if surface_k > 0 else 'off'}, see "Complete scans" |

## Data

Generated on the fly (`aranet train --stream`, docs/training.md "Samples generated on the fly"):
every sample of every epoch is a fresh procedural part of one of the eight families (car body
shell, bogie frame, wheelset, coupler, I-beam, T-joint, bracket, nose cone; 2048 points) with a
fresh corruption from the default training mix (PF-Net viewpoint crops and random-direction crops at
10–50 %, fixture occlusion, self-occlusion, rare scattered removals, 5 % whole scans; input-only
jitter / spatter / density changes on 30 %), seeded by (seed, split, epoch, index). {notes.get('data', '')}Val and test
parts are the generator's own splits, never trained on. **No real scanner data was used.**

## Training

```sh
{notes['commands']}
```

{notes['plan']}
""" + (f"""
This directory was built from the run's chosen epoch by `{a.built_by}` (the familiarity
reference, the calibration and every report below).
""" if a.built_by else "") + f"""
## Metrics (test split, PF-Net protocol)

From `eval.json` / `eval.md` (`aranet eval --dataset stream --split test`, {overall(p25)['samples'] // 8}
generated test parts per family). The PF-Net protocol: the 2048-point part in its unit sphere,
the 25 % (50 %) nearest to one of PF-Net's 5 viewpoints cut, the rest sent through the service as
a scan in mm off the origin, the prediction mapped back and scored against the cut (×1000,
squared distances as the paper prints them, ± one standard error). Unlike PF-Net's own protocol
the model does not see the scan in the complete part's frame: it must find the hole from the
scan alone.

### PF-Net 25 % crop, the complete part's unit sphere (PF-Net's frame)

{family_table(p25['rows'], 'part')}

### PF-Net 25 % crop, the scan's normalised frame (what the model sees)

{family_table(p25['rows'], 'scan')}

### Summary (all families, Gt→Pre / Pre→Gt ×1000 ± s.e.)

| table | test, part frame | test, scan frame | val, part frame |
|---|---:|---:|---:|
""" + "\n".join(
        f"| `{n}` | {pair(overall(table(test, n)), 'part')} | {pair(overall(table(test, n)), 'scan')} | "
        f"{pair(overall(table(val, n)), 'part')} |" for n in ("pfnet_25", "pfnet_50", "mixed")) + f"""

Against the paper's ARaNet means on ShapeNet-Part (Gt→Pre {TARGETS[0]}, Pre→Gt {TARGETS[1]}):
Gt→Pre {all25['gt_to_pre_x1000']:.2f} ± {all25['gt_to_pre_sem_x1000']:.2f}
({all25['gt_to_pre_x1000'] / TARGETS[0]:.2f}× the target); Pre→Gt
{all25['pre_to_gt_x1000']:.2f} ± {all25['pre_to_gt_sem_x1000']:.2f}
({all25['pre_to_gt_x1000'] / TARGETS[1]:.1f}× the target), most of it the `{worst['family']}`
({worst['part']['pre_to_gt_x1000']:.0f} ± {worst['part']['pre_to_gt_sem_x1000']:.0f}; the other
seven families {min(others):.1f}–{max(others):.1f}).{BEAM if worst['family'] == 'i_beam' else ''}

**What the predictions look like** (`figures/`, scan | prediction in red over the scan in grey |
complete part, two viewpoints each, an axis key in the scan's unit sphere in every panel): {notes['pictures']}

**Resilience** — {test['resilience'][0]['samples']} test parts (stratified over the families)
corrupted afresh per cell; the completed cloud (observed ∪ predicted, what the service answers)
against the complete part, Chamfer-L2 / the oracle's floor (observed ∪ the true missing points),
the achieved missing ratio in brackets:

{resilience_table(test['resilience'])}

**The paper's criteria** (docs/training.md): {criteria_line}.

""" + served_paragraph(cal, vs_previous) + f"""
## Complete scans (surface filter)

On whole scans (nothing missing), after the hole gate and with the shipped
`surface_k = {surface_k:g}`, {shipped_k['complete_far'] * 100:.1f} % of all predicted points are
kept and lie farther than 0.03 from the part (test; the target ≤ 10 %, read as a share of
all predicted points: D-train-21); {shipped_k['complete_blob'] * 100:.0f} % of the kept ones do.
The filter drops predicted points on the observed surface, so what it keeps of a complete scan
is the far ones: """ + ", ".join(
        f"at k = {s['k']:g} {s['complete_kept'] * 100:.0f} % kept, {s['complete_blob'] * 100:.0f} % of them far"
        for s in test["surface"] if s["k"] in (1.0, 2.0)) + f""" (`eval.md`; {filter_note}). A caller may still ask for a factor per request.

## Hole gate (`quality.hole`)

{notes['hole_gate']}

## Latency

End to end at batch 1 (normalise, FPS pyramid, forward, the service's post-processing: gate, surface
filter, back to mm, quality block), the machine otherwise idle:
**median {latency['median_ms']:.1f} ms, p95 {latency['p95_ms']:.1f} ms** over {latency['samples']}
test scans (`aranet eval --model models/{a.model.name} --dataset stream --split test
--parts-per-family 25 --resilience-samples 0 --no-figures`, release build, 2-core CPU). The full
test evaluation reports median {test['latency']['median_ms']:.1f} / p95
{test['latency']['p95_ms']:.1f} ms over {test['latency']['samples']} scans, taken while other work
shared the cores.

""" + calibration_section(cal) + f"""
A caller with a CAD reference should send it and read `quality.reference` instead.

""" + scanner_section(a.model, test) + """
## Limits

""" + "\n".join(f"- {item}" for item in notes["limits"]) + f"""
- {notes['control']}
"""
    out = a.out or a.model / "MODEL_CARD.md"
    out.write_text(card)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
