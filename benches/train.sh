#!/usr/bin/env bash
# Training step time of `aranet train` beside PyTorch's for the same network, loss, optimiser
# and batch, in one run on this machine:
#   benches/train.sh [ARCH] [STEPS] [OUT_DIR]      (default aranet-compact, 20, target/bench-train)
# Ours: the release binary, `aranet train --stream --no-adversarial --batch 8` for WARMUP + STEPS
# steps on 2 Rayon threads; the step time is each step log line's `ms` less its `data_ms` (the
# generation of the batch, which PyTorch's side does not do), and the data time is reported
# apart. PyTorch: benches/python/train_ref.py (tests/python/model_reference.py's module, 2
# threads). Needs the torch venv (tests/python/torch-venv.sh). Writes OUT_DIR/train.json and
# prints a Markdown table. Run it on an idle machine.
set -euo pipefail
cd "$(dirname "$0")/.."
arch=${1:-aranet-compact}
steps=${2:-20}
out=$(realpath -m "${3:-target/bench-train}")
warmup=3
threads=2
mkdir -p "$out"
cargo build --release --quiet
torch_python=$(tests/python/torch-venv.sh)

rm -rf "$out/run"
RAYON_NUM_THREADS=$threads target/release/aranet train --stream --arch "$arch" --no-adversarial \
  --batch 8 --epoch-samples 100000 --max-steps $((warmup + steps)) --out "$out/run" \
  >"$out/aranet.log" 2>&1 || grep -q "continue with --resume" "$out/aranet.log"
"$torch_python" benches/python/train_ref.py --arch "$arch" --batch 8 --steps "$steps" \
  --warmup "$warmup" --threads "$threads" >"$out/pytorch.json"

"$torch_python" - "$out" "$warmup" "$arch" <<'EOF'
import json, sys
import numpy as np
out, warmup, arch = sys.argv[1], int(sys.argv[2]), sys.argv[3]
lines = [json.loads(l) for l in open(f"{out}/run/train_log.jsonl") if '"type":"step"' in l]
timed = lines[warmup:]
step = np.array([l["ms"] - l["data_ms"] for l in timed])
data = np.array([l["data_ms"] for l in timed])
torch = json.load(open(f"{out}/pytorch.json"))
ours = {"step_ms_median": float(np.median(step)), "step_ms_p10": float(np.percentile(step, 10)),
        "step_ms_p90": float(np.percentile(step, 90)), "data_ms_median": float(np.median(data)),
        "steps": len(timed)}
json.dump({"arch": arch, "aranet": ours, "pytorch": torch}, open(f"{out}/train.json", "w"), indent=1)
ratio = ours["step_ms_median"] / torch["step_ms_median"]
print(f"| runtime | step ms, median | p10 | p90 | batch data ms |")
print(f"|---|---|---|---|---|")
print(f"| aranet train ({arch}, B 8) | {ours['step_ms_median']:.0f} | {ours['step_ms_p10']:.0f} | {ours['step_ms_p90']:.0f} | {ours['data_ms_median']:.0f} |")
print(f"| {torch['runtime']} | {torch['step_ms_median']:.0f} | {torch['step_ms_p10']:.0f} | {torch['step_ms_p90']:.0f} | – |")
print(f"\nours / PyTorch: {ratio:.2f}")
EOF
