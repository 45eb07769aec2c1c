"""Times one training step of a completion generator in PyTorch, beside `aranet train`.

    train_ref.py [--arch aranet-compact] [--batch 8] [--steps 20] [--warmup 3] [--threads 2]

The network is tests/python/model_reference.py's `Generator` (the same function and parameter
names as the Burn module), in train mode. The step is `aranet train --no-adversarial`'s
(crates/train/src/trainer.rs, loss.rs): the reference's `training_loss` (PF-Net's Chamfer of the
fine, coarse and medium levels with the α of its first stage, × 100), Adam(lr 1e-4, β 0.9/0.999, ε 1e-5, L2 weight decay
1e-3), zero_grad + forward + backward + step. Inputs and targets are random clouds in the unit
ball of the model's sizes (timing does not depend on the values).

Prints one JSON object: per step ms (median, p10, p90 of STEPS timed steps after WARMUP).
"""

import argparse
import json
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests", "python"))
import model_reference as ref  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--arch", default="aranet-compact")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    model, scales = ref.build(args.arch, "missing_region")
    model.train()
    opt = torch.optim.Adam(
        model.parameters(), lr=1e-4, betas=(0.9, 0.999), eps=1e-5, weight_decay=1e-3
    )
    xs = ref.inputs(gen, args.batch, scales)
    targets = ref.training_targets(gen, args.batch, ref.FINE_POINTS["missing_region"])

    def step():
        opt.zero_grad(set_to_none=True)
        loss = ref.training_loss(model(xs), targets)
        loss.backward()
        opt.step()

    for _ in range(args.warmup):
        step()
    times = []
    for _ in range(args.steps):
        t0 = time.perf_counter()
        step()
        times.append((time.perf_counter() - t0) * 1e3)
    t = np.array(times)
    print(
        json.dumps(
            {
                "runtime": f"pytorch {torch.__version__}",
                "arch": args.arch,
                "batch": args.batch,
                "threads": args.threads,
                "steps": args.steps,
                "step_ms_median": float(np.median(t)),
                "step_ms_p10": float(np.percentile(t, 10)),
                "step_ms_p90": float(np.percentile(t, 90)),
            }
        )
    )


if __name__ == "__main__":
    main()
