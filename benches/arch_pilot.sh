#!/usr/bin/env bash
# The architecture comparison under the chosen pose treatment: each network trained from scratch
# on generated parts turned by a random rotation each (SO(3)), read in the scan's principal
# frame, at one budget, several seeds per arm:
#   benches/arch_pilot.sh ARM SEED RUNS_DIR [EPOCHS]
#   benches/arch_pilot.sh eval RUNS_DIR [PARTS_PER_FAMILY]
# ARM: aranet (ARaNet at the rail widths), no-attention, no-refinement (its ablations) or pfnet
# (PF-Net's topology at the same widths). SEED: the stream's, the initialisation's and the epoch
# order's seed. Starts RUNS_DIR/ARM-SEED, or resumes it exactly when it has a checkpoint. One
# Rayon thread, so two arms run side by side on two cores. EPOCHS (default 14) of 250 steps.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "$1" = eval ]; then
  # Every run's chosen epoch on the val parts under the any-pose table (SO(3), random cut,
  # noise 0.005); two runs at a time, one thread each. Reports in RUNS_DIR/eval/<run>-so3/.
  runs=$(realpath -m "$2")
  parts=${3:-50}
  mkdir -p "$runs/eval"
  jobs=()
  for best in "$runs"/*/best; do
    run=$(basename "$(dirname "$best")")
    RAYON_NUM_THREADS=1 target/release/aranet eval --model "$best" --dataset stream \
      --split val --parts-per-family "$parts" --resilience-samples 0 --pose so3 \
      --cut random --noise 0.005 --no-figures --out "$runs/eval/$run-so3" \
      >"$runs/eval/$run-so3.log" 2>&1 &
    jobs+=($!)
    if [ ${#jobs[@]} -ge 2 ]; then wait "${jobs[0]}"; jobs=("${jobs[@]:1}"); fi
  done
  wait
  exit 0
fi
arm=$1
seed=$2
runs=$(realpath -m "$3")
epochs=${4:-14}
case "$arm" in
  aranet) arch=aranet-compact; sizes=aranet-rail ;;
  no-attention) arch=aranet-compact; sizes=aranet-rail-no-attention ;;
  no-refinement) arch=aranet-compact; sizes=aranet-rail-no-refinement ;;
  pfnet) arch=pfnet; sizes=pfnet-rail ;;
  *) echo "ARM is aranet, no-attention, no-refinement or pfnet" >&2; exit 2 ;;
esac
out="$runs/$arm-$seed"
plan=(--epochs "$epochs" --lr-decay-at 0.6,0.9 --lr-gamma 0.25 --alpha-at 0.0001,0.0001)
export RAYON_NUM_THREADS=1
if [ -f "$out/checkpoint/state.json" ]; then
  exec target/release/aranet train --resume --out "$out" "${plan[@]}"
fi
# The arm's sizes and the any-pose stream in one configuration.
mkdir -p "$out"
cat "configs/train/$sizes.toml" configs/train/stream-any-pose.toml >"$out/config.toml"
exec target/release/aranet train --arch "$arch" --config "$out/config.toml" --stream \
  --stream-seed "$((300 + seed))" --stream-pose so3 --pose-frame principal \
  --epoch-samples 2000 --batch 8 --seed "$seed" --lr 5e-4 --weight-decay 0 --no-adversarial \
  --hole-weight 0.5 --hole-lr 1e-3 --emd-weight 0.2 --val-samples 96 "${plan[@]}" --out "$out"
