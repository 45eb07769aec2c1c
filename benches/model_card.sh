#!/usr/bin/env bash
# Every evaluation a model card reports, on the shipped weights, then the card itself:
#   benches/model_card.sh MODEL_DIR NOTES.json RUN_DIR [REAL_ROOT]
# (e.g. models/aranet-rail benches/results/training/pfnet-emd3-card-notes.json
#  ~/aranet-runs/card ~/.cache/aranet-real/out). Two evaluations run side by side on the two
# cores: the test split under every scan protocol with resilience (eval.json), and beside it the
# single views, the real held-out shapes (when REAL_ROOT holds `data/real/fetch.py`'s output)
# and the val split; then, alone on the machine, the latency run. The reports and a selection of
# figures are copied into MODEL_DIR with the card's notes, and benches/model_card.py writes
# MODEL_DIR/MODEL_CARD.md from MODEL_DIR alone.
# About 75 minutes on 2 cores. ARANET=BIN uses that binary instead of building one; CARD_PARTS
# (default 200) sets the test parts per family (val and latency take at most 25);
# CARD_EVAL_FLAGS adds flags to every generated-part evaluation (e.g. --stream-points 256);
# BUILT_BY, the command that built the model directory, is named in the card.
set -euo pipefail
cd "$(dirname "$0")/.."
model=$1
notes=$2
runs=$(realpath -m "$3")
real=${4:-}
mkdir -p "$runs"
# ARANET: a binary already built (scripts/ship-model.sh passes its own), else this checkout's.
if [ -z "${ARANET:-}" ]; then
  cargo build --release --quiet --bin aranet
  ARANET=target/release/aranet
fi
exe="$runs/aranet"
cp "$ARANET" "$exe"   # the binary the reports came from, whatever is built later

parts=${CARD_PARTS:-200}
few=$((parts < 25 ? parts : 25))
read -r -a stream <<<"--dataset stream ${CARD_EVAL_FLAGS:-}"
eval_() { "$exe" eval --model "$model" "$@"; }

test_split() {
  eval_ "${stream[@]}" --split test --parts-per-family "$parts" --resilience-samples 32 \
    --pose canonical,yaw,so3 --cut viewpoints,random --noise 0,0.005 --out "$runs/test"
}
beside() {
  eval_ "${stream[@]}" --split test --parts-per-family "$parts" --resilience-samples 0 \
    --view bare,plane,plane-removed --view-points 100000 --out "$runs/single-view"
  if [ -n "$real" ]; then
    eval_ --dataset real --root "$real" --split test --pose canonical,so3 --cut random \
      --noise 0,0.005 --resilience-samples 0 --out "$runs/real"
  fi
  eval_ "${stream[@]}" --split val --parts-per-family "$few" --resilience-samples 0 --no-figures \
    --out "$runs/val"
}
test_split >"$runs/test.log" 2>&1 &
test_pid=$!
beside >"$runs/beside.log" 2>&1
wait "$test_pid"
eval_ "${stream[@]}" --split test --parts-per-family "$few" --resilience-samples 0 --no-figures \
  --out "$runs/latency" >"$runs/latency.log" 2>&1

# The reports, the canonical figures and those of the turned, single-view and real tables.
cp "$runs/test/report.json" "$model/eval.json"
cp "$runs/test/report.md" "$model/eval.md"
rm -rf "$model/figures"
mkdir -p "$model/figures"
cp "$runs"/test/figures/*.png "$model/figures/"
cp -r "$runs/test/figures/so3_random" "$model/figures/"
cp "$runs/single-view/report.json" "$model/eval-single-view.json"
cp "$runs/single-view/report.md" "$model/eval-single-view.md"
cp -r "$runs/single-view/figures/single_view_plane_removed" "$model/figures/"
if [ -n "$real" ]; then
  cp "$runs/real/report.json" "$model/eval-real.json"
  cp "$runs/real/report.md" "$model/eval-real.md"
  mkdir -p "$model/figures/real"
  cp "$runs"/real/figures/so3_random/*.png "$model/figures/real/"
fi
# The card's inputs stay in the model directory, so the card can be regenerated from it alone
# (tests/it/shipped_model.rs does): the notes (with the command that built the directory), the
# val and latency reports.
cp "$runs/val/report.json" "$model/eval-val.json"
cp "$runs/latency/report.json" "$model/eval-latency.json"
BUILT_BY="${BUILT_BY:-}" python3 - "$notes" "$model/card-notes.json" <<'PY'
import json, os, sys
notes = json.load(open(sys.argv[1]))
if os.environ["BUILT_BY"]:
    notes["built_by"] = os.environ["BUILT_BY"]
with open(sys.argv[2], "w") as f:
    json.dump(notes, f, indent=2, ensure_ascii=False)
    f.write("\n")
PY
python3 benches/model_card.py "$model"
