#!/usr/bin/env bash
# Model forward benchmarks, ours and the references in one run on this machine:
#   benches/models.sh [OUT_DIR]      (default target/bench-models)
# Per architecture, back to back: `aranet bench` on flex (1 worker, then 2 workers sharing one
# model; then both again with `--precision bf16`, f32 where the CPU lacks AVX512-BF16), on ndarray, the module (unfused) form on both backends at batch 1, then
# benches/python/models_ref.py (PyTorch eager, ONNX Runtime; 2 threads). The load average is
# recorded before and after each architecture; benches/models_table.py turns the JSON files into BENCHMARKS.md's
# tables (OUT_DIR/table.md). Needs a release build (`cargo build --release`) and the torch venv.
# Environment: ARANET_BIN, ARANET_TORCH_PYTHON, BATCHES (1,2,4,8), REPS (20), ARCHS, SKIP_NDARRAY
# (1: no ndarray runs, for a shorter run of the flex and reference columns).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-target/bench-models}
bin=${ARANET_BIN:-target/release/aranet}
py=${ARANET_TORCH_PYTHON:-$(tests/python/torch-venv.sh)}
batches=${BATCHES:-1,2,4,8}
reps=${REPS:-20}
archs=${ARCHS:-aranet-full pfnet aranet-compact pcn}
mkdir -p "$out"
for arch in $archs; do
  cut -d' ' -f1-3 /proc/loadavg > "$out/$arch-load.txt"
  "$bin" bench --arch "$arch" --batch "$batches" --reps "$reps" --json "$out/$arch-flex.json" >/dev/null
  "$bin" bench --arch "$arch" --batch "$batches" --reps "$reps" --workers 2 \
    --json "$out/$arch-flex-w2.json" >/dev/null
  "$bin" bench --arch "$arch" --batch "$batches" --reps "$reps" --precision bf16 \
    --json "$out/$arch-flex-bf16.json" >/dev/null
  "$bin" bench --arch "$arch" --batch "$batches" --reps "$reps" --workers 2 --precision bf16 \
    --json "$out/$arch-flex-bf16-w2.json" >/dev/null
  "$bin" bench --arch "$arch" --batch 1 --reps "$reps" --form module \
    --json "$out/$arch-flex-module.json" >/dev/null
  if [ "${SKIP_NDARRAY:-0}" != 1 ]; then
    "$bin" bench --arch "$arch" --batch "$batches" --reps $(( (reps + 1) / 2 )) --backend ndarray \
      --json "$out/$arch-ndarray.json" >/dev/null
    # ndarray's direct convolution is slow: two timed runs at batch 1.
    "$bin" bench --arch "$arch" --batch 1 --reps 2 --warmup 1 --backend ndarray --form module \
      --json "$out/$arch-ndarray-module.json" >/dev/null
  fi
  "$py" benches/python/models_ref.py --arch "$arch" --batch "$batches" --reps "$reps" \
    --json "$out/$arch-reference.json" >/dev/null
  cut -d' ' -f1-3 /proc/loadavg >> "$out/$arch-load.txt"
done
"$py" benches/models_table.py "$out" > "$out/table.md"
cat "$out/table.md"
