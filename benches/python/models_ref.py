"""Times the completion networks in PyTorch eager and ONNX Runtime, for BENCHMARKS.md.

    models_ref.py [--arch pfnet,aranet-full,aranet-compact,pcn] [--batch 1,2,4,8] [--reps 20]
                  [--warmup 3] [--threads 2] [--skip-onnx] [--json FILE]

The networks are tests/python/model_reference.py's modules (the same parameter names and the
same function as the Burn modules, checked by tests/model_parity.rs), seeded weights, missing-
region output, eval mode. PyTorch eager: torch.set_num_threads(THREADS), inference_mode.
ONNX Runtime: the module exported with torch.onnx.export (TorchScript exporter, opset 17,
dynamic batch axis), all graph optimisations, intra_op_num_threads=THREADS, one inter-op
thread. Inputs are random clouds in the unit ball (timing does not depend on the values).

Per architecture, runtime and batch size: forward ms per sample (median and p90 of REPS timed
runs after WARMUP), batch ms, samples/s (batch / median batch time), and the peak resident
memory of the run (VmHWM after resetting it through /proc/self/clear_refs, as `aranet bench`).
Prints one JSON object.
"""

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests", "python"))
import model_reference as ref  # noqa: E402


def status_mib(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field):
                return int(line.split()[1]) / 1024.0
    return None


def reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def stats(v):
    v = sorted(v)
    at = lambda q: v[int(round((len(v) - 1) * q))]  # noqa: E731
    return {"median": at(0.5), "p90": at(0.9), "min": v[0], "max": v[-1]}


def time_runs(fn, batch, reps, warmup):
    before = status_mib("VmRSS:")
    reset = reset_peak()
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    per_batch = stats(times)
    return {
        "batch": batch,
        "forwards": reps,
        "ms_per_sample": stats([t / batch for t in times]),
        "ms_per_batch": per_batch,
        "throughput_samples_per_s": batch * 1e3 / per_batch["median"],
        "peak_rss_mib": status_mib("VmHWM:") if reset else None,
        "rss_before_mib": before,
    }


class Wrapped(torch.nn.Module):
    """Tensor inputs, tensor outputs (fine, coarse, medium[, refined]) for export."""

    def __init__(self, model, pcn):
        super().__init__()
        self.model, self.pcn = model, pcn

    def forward(self, *xs):
        out = self.model(xs[0]) if self.pcn else self.model(list(xs))
        return tuple(out[k] for k in ("fine", "coarse", "medium", "refined") if k in out)


def inputs(scales, batch, gen):
    clouds = [ref.normalised_cloud(gen, scales[0]) for _ in range(batch)]
    return [torch.stack([c[:n] for c in clouds]).contiguous() for n in scales]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", default="pfnet,aranet-full,aranet-compact,pcn")
    ap.add_argument("--batch", default="1,2,4,8")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--skip-onnx", action="store_true")
    ap.add_argument("--json")
    args = ap.parse_args()
    batches = [int(b) for b in args.batch.split(",")]

    torch.manual_seed(0)
    torch.set_num_threads(args.threads)
    gen = torch.Generator().manual_seed(1)
    report = {
        "torch": torch.__version__,
        "threads": args.threads,
        "load_average": list(os.getloadavg()),
        "results": [],
    }
    ort = None
    if not args.skip_onnx:
        import onnxruntime as ort

        report["onnxruntime"] = ort.__version__
    for arch in args.arch.split(","):
        model, scales = ref.build(arch, "missing_region")
        model.eval()
        pcn = arch == "pcn"
        wrapped = Wrapped(model, pcn).eval()
        n_in = 1 if pcn else 3
        runs = {"pytorch": [], "onnxruntime": []}
        for b in batches:
            xs = inputs(scales, b, gen)[:n_in]

            def eager():
                with torch.inference_mode():
                    wrapped(*xs)

            r = time_runs(eager, b, args.reps, args.warmup)
            runs["pytorch"].append(r)
            print(f"{arch} pytorch batch {b}: {r['ms_per_sample']['median']:.2f} ms/sample",
                  file=sys.stderr)
        if ort is not None:
            with tempfile.TemporaryDirectory() as tmp:
                path = os.path.join(tmp, f"{arch}.onnx")
                example = tuple(inputs(scales, 2, gen)[:n_in])
                names = [f"scale{i}" for i in range(n_in)]
                with torch.no_grad():
                    torch.onnx.export(
                        wrapped, example, path, input_names=names, opset_version=17,
                        dynamic_axes={n: {0: "batch"} for n in names}, dynamo=False,
                    )
                opts = ort.SessionOptions()
                opts.intra_op_num_threads = args.threads
                opts.inter_op_num_threads = 1
                opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
                session = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
                # The exported graph gives the same outputs as eager (checked once per arch).
                xs = inputs(scales, 1, gen)[:n_in]
                feed = {n: x.numpy() for n, x in zip(names, xs)}
                with torch.inference_mode():
                    want = wrapped(*xs)[0].numpy()
                got = session.run(None, feed)[0]
                report.setdefault("onnx_max_abs_diff", {})[arch] = float(np.abs(got - want).max())
                for b in batches:
                    xs = inputs(scales, b, gen)[:n_in]
                    feed = {n: x.numpy() for n, x in zip(names, xs)}
                    r = time_runs(lambda: session.run(None, feed), b, args.reps, args.warmup)
                    runs["onnxruntime"].append(r)
                    print(f"{arch} onnxruntime batch {b}: "
                          f"{r['ms_per_sample']['median']:.2f} ms/sample", file=sys.stderr)
                del session
        report["results"].append({"arch": arch, "runs": runs})
    text = json.dumps(report, indent=1)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text)
    print(text)


if __name__ == "__main__":
    main()
