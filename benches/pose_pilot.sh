#!/usr/bin/env bash
# The pose-treatment pilot: the shipped weights fine-tuned on generated parts turned by a
# random rotation each (SO(3)), one arm per pose treatment, at one budget:
#   benches/pose_pilot.sh ARM SEED RUNS_DIR [EPOCHS]
#   benches/pose_pilot.sh eval RUNS_DIR [PARTS_PER_FAMILY]
# ARM: augment (the scan's own frame: the network must learn every orientation) or principal
# (the scan's principal frame: every pose of a scan is one input). SEED: the stream's and the
# epoch order's seed. Starts RUNS_DIR/ARM-SEED, or resumes it exactly when it has a checkpoint.
# One Rayon thread, so two arms run side by side on two cores. EPOCHS (default 24) of 250 steps.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "$1" = eval ]; then
  # Every run's chosen epoch (RUNS_DIR/*/best) on the val parts, under the any-pose table
  # (SO(3), random cut, noise 0.005) and PF-Net's canonical one; two runs at a time, one
  # thread each. Reports in RUNS_DIR/eval/<run>-{so3,canonical}/.
  runs=$(realpath -m "$2")
  parts=${3:-50}
  mkdir -p "$runs/eval"
  jobs=()
  for best in "$runs"/*/best; do
    run=$(basename "$(dirname "$best")")
    for table in "so3 random 0.005" "canonical viewpoints 0"; do
      read -r pose cut noise <<<"$table"
      RAYON_NUM_THREADS=1 target/release/aranet eval --model "$best" --dataset stream \
        --split val --parts-per-family "$parts" --resilience-samples 0 --pose "$pose" \
        --cut "$cut" --noise "$noise" --out "$runs/eval/$run-$pose" \
        >"$runs/eval/$run-$pose.log" 2>&1 &
      jobs+=($!)
      if [ ${#jobs[@]} -ge 2 ]; then wait "${jobs[0]}"; jobs=("${jobs[@]:1}"); fi
    done
  done
  wait
  exit 0
fi
arm=$1
seed=$2
runs=$(realpath -m "$3")
epochs=${4:-24}
case "$arm" in
  augment) frame=scan ;;
  principal) frame=principal ;;
  *) echo "ARM is augment or principal" >&2; exit 2 ;;
esac
out="$runs/$arm-$seed"
plan=(--epochs "$epochs" --lr-decay-at 0.6,0.9 --lr-gamma 0.25 --alpha-at 0.0001,0.0001)
export RAYON_NUM_THREADS=1
if [ -f "$out/checkpoint/state.json" ]; then
  exec target/release/aranet train --resume --out "$out" "${plan[@]}"
fi
exec target/release/aranet train --init-from models/aranet-rail \
  --config configs/train/stream-any-pose.toml --stream --stream-seed "$((100 + seed))" \
  --stream-pose so3 --pose-frame "$frame" --epoch-samples 2000 --batch 8 --seed "$seed" \
  --lr 1e-4 --weight-decay 0 --no-adversarial --hole-weight 0.5 --hole-lr 1e-3 \
  --emd-weight 0.2 --val-samples 96 "${plan[@]}" --out "$out"
