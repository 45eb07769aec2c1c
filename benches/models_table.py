"""Markdown tables for BENCHMARKS.md from benches/models.sh's JSON files.

    models_table.py OUT_DIR
"""

import json
import os
import sys


def load(out, name):
    path = os.path.join(out, name)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def by_batch(report):
    return {r["batch"]: r for r in report["runs"]} if report else {}


def med(run):
    return run["ms_per_sample"]["median"] if run else None


def fmt(v, digits=1):
    return "—" if v is None else f"{v:.{digits}f}"


def ratio(a, b):
    return "—" if a is None or b is None else f"{a / b:.2f}"


def main():
    out = sys.argv[1]
    archs = [a for a in ("aranet-full", "pfnet", "aranet-compact", "pcn")
             if load(out, f"{a}-flex.json")]
    loads = {a: " → ".join(" ".join(line.split()) for line in
                           open(os.path.join(out, f"{a}-load.txt")).read().splitlines())
             for a in archs}
    first = load(out, f"{archs[0]}-flex.json")
    ref0 = load(out, f"{archs[0]}-reference.json")
    print(f"CPU: {first.get('cpu')}, {first.get('cores')} cores; torch {ref0['torch']}, "
          f"onnxruntime {ref0.get('onnxruntime')}, {ref0['threads']} threads. "
          "Load average (1/5/15 min) before → after each architecture: "
          + "; ".join(f"{a} {l}" for a, l in loads.items()) + ".")
    print()
    print("Forward ms per sample, median (p90) over the timed runs; ratio = Burn flex ÷ reference "
          "(below 1: we are faster).")
    print()
    print("| arch | batch | Burn flex | Burn ndarray | PyTorch eager | ONNX Runtime "
          "| flex ÷ PyTorch | flex ÷ ORT | ndarray ÷ PyTorch | peak RSS flex / PyTorch MiB |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for arch in archs:
        flex = by_batch(load(out, f"{arch}-flex.json"))
        nd = by_batch(load(out, f"{arch}-ndarray.json"))
        ref = load(out, f"{arch}-reference.json")
        runs = ref["results"][0]["runs"]
        pt = {r["batch"]: r for r in runs["pytorch"]}
        ort = {r["batch"]: r for r in runs["onnxruntime"]}
        for b in sorted(flex):
            f, n, p, o = flex.get(b), nd.get(b), pt.get(b), ort.get(b)
            cell = lambda r: "—" if r is None else (  # noqa: E731
                f"{med(r):.1f} ({r['ms_per_sample']['p90']:.1f})")
            rss = f"{fmt(f and f['peak_rss_mib'], 0)} / {fmt(p and p['peak_rss_mib'], 0)}"
            print(f"| {arch} | {b} | {cell(f)} | {cell(n)} | {cell(p)} | {cell(o)} "
                  f"| {ratio(med(f), med(p))} | {ratio(med(f), med(o))} "
                  f"| {ratio(med(n), med(p))} | {rss} |")
    print()
    print("Throughput, samples/s with both cores busy: Burn flex with 2 workers (threads sharing "
          "one model, each its own loop) against PyTorch eager and ONNX Runtime with 2 threads; "
          "best batch size of each, and batch 1.")
    print()
    print("| arch | Burn flex 2 workers, b=1 | best (batch) | PyTorch b=1 | best (batch) "
          "| ORT b=1 | best (batch) | Burn best ÷ PyTorch best | Burn best ÷ ORT best |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for arch in archs:
        w2 = load(out, f"{arch}-flex-w2.json")["runs"]
        ref = load(out, f"{arch}-reference.json")["results"][0]["runs"]

        def best(runs):
            r = max(runs, key=lambda r: r["throughput_samples_per_s"])
            return r["throughput_samples_per_s"], r["batch"]

        def at1(runs):
            return next((r["throughput_samples_per_s"] for r in runs if r["batch"] == 1), None)

        bw, bwb = best(w2)
        bp, bpb = best(ref["pytorch"])
        bo, bob = best(ref["onnxruntime"])
        print(f"| {arch} | {fmt(at1(w2))} | {bw:.1f} ({bwb}) | {fmt(at1(ref['pytorch']))} "
              f"| {bp:.1f} ({bpb}) | {fmt(at1(ref['onnxruntime']))} | {bo:.1f} ({bob}) "
              f"| {bw / bp:.2f} | {bw / bo:.2f} |")
    print()
    print("Layer form, batch 1, ms per sample (median): the modules as trained (Burn's Conv2d / "
          "Conv1d + BatchNorm) against the fused inference form (1×1 convolutions as matmuls on "
          "channel-first maps, BatchNorm folded).")
    print()
    print("| arch | flex module | flex fused | module ÷ fused | ndarray module | ndarray fused "
          "| module ÷ fused |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for arch in archs:
        fm = med(by_batch(load(out, f"{arch}-flex-module.json")).get(1))
        ff = med(by_batch(load(out, f"{arch}-flex.json")).get(1))
        nm = med(by_batch(load(out, f"{arch}-ndarray-module.json")).get(1))
        nf = med(by_batch(load(out, f"{arch}-ndarray.json")).get(1))
        print(f"| {arch} | {fmt(fm)} | {fmt(ff)} | {ratio(fm, ff)} | {fmt(nm)} | {fmt(nf)} "
              f"| {ratio(nm, nf)} |")

    bf16 = [a for a in archs if load(out, f"{a}-flex-bf16.json")]
    if bf16:
        print()
        print("Precision (flex, fused): ms per sample, median, f32 against `--precision bf16` (the "
              "encoders' point-wise products and the fully connected layers in bf16 with f32 "
              "accumulation; the precision the run reports), and ONNX Runtime f32; then "
              "throughput with both cores busy (2 workers; ORT 2 threads), best batch.")
        print()
        print("| arch | batch | precision run | f32 | bf16 | f32 ÷ bf16 | ORT f32 | bf16 ÷ ORT |")
        print("|---|---:|---|---:|---:|---:|---:|---:|")
        for arch in bf16:
            f32 = by_batch(load(out, f"{arch}-flex.json"))
            report = load(out, f"{arch}-flex-bf16.json")
            b16 = by_batch(report)
            ort = {r["batch"]: r for r in
                   load(out, f"{arch}-reference.json")["results"][0]["runs"]["onnxruntime"]}
            for b in sorted(b16):
                a, h, o = med(f32.get(b)), med(b16.get(b)), med(ort.get(b))
                print(f"| {arch} | {b} | {report.get('precision', '?')} | {fmt(a)} | {fmt(h)} "
                      f"| {ratio(a, h)} | {fmt(o)} | {ratio(h, o)} |")
        print()
        print("| arch | f32 2 workers best (batch) | bf16 2 workers best (batch) | ORT best (batch) "
              "| bf16 ÷ ORT throughput |")
        print("|---|---:|---:|---:|---:|")
        for arch in bf16:
            def best(runs):
                r = max(runs, key=lambda r: r["throughput_samples_per_s"])
                return r["throughput_samples_per_s"], r["batch"]
            fw, fb = best(load(out, f"{arch}-flex-w2.json")["runs"])
            hw, hb = best(load(out, f"{arch}-flex-bf16-w2.json")["runs"])
            ow, ob = best(load(out, f"{arch}-reference.json")["results"][0]["runs"]["onnxruntime"])
            print(f"| {arch} | {fw:.1f} ({fb}) | {hw:.1f} ({hb}) | {ow:.1f} ({ob}) | {hw / ow:.2f} |")


if __name__ == "__main__":
    main()
