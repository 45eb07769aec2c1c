#!/usr/bin/env bash
# The architecture comparison under the chosen pose treatment: each network trained from scratch
# on generated parts turned by a random rotation each (SO(3)), read in the scan's principal
# frame, at one budget, several seeds per arm:
#   benches/arch_pilot.sh ARM SEED RUNS_DIR [EPOCHS]
#   benches/arch_pilot.sh eval RUNS_DIR [PARTS_PER_FAMILY]
#   benches/arch_pilot.sh lane RUNS_DIR "ARM SEED"...
# ARM: aranet (ARaNet at the rail widths), no-attention, no-refinement (its ablations) or pfnet
# (PF-Net's topology at the same widths). SEED: the stream's, the initialisation's and the epoch
# order's seed. Starts RUNS_DIR/ARM-SEED, or resumes it exactly when it has a checkpoint. One
# Rayon thread, so two arms run side by side on two cores. EPOCHS (default 14) of 250 steps.
set -euo pipefail
cd "$(dirname "$0")/.."
. benches/lib/pilot.sh
if [ "$1" = eval ]; then
  # Every run's chosen epoch under the any-pose table (SO(3), random cut, noise 0.005).
  pilot_eval "$2" "${3:-50}" "--no-figures" "so3 random 0.005"
  exit 0
fi
if [ "$1" = lane ]; then
  # Each run in turn (one that finished ends at once, one that stopped resumes exactly);
  # stops at the first that fails or is interrupted, so a SIGINT to its training ends the lane.
  runs=$2
  shift 2
  for item in "$@"; do
    read -r arm seed <<<"$item"
    "$0" "$arm" "$seed" "$runs"
  done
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
# The arm's sizes and the any-pose stream in one configuration (read only when starting).
mkdir -p "$out"
[ -f "$out/config.toml" ] ||
  cat "configs/train/$sizes.toml" configs/train/stream-any-pose.toml >"$out/config.toml"
pilot_train "$out" "$epochs" --arch "$arch" --config "$out/config.toml" --stream \
  --stream-seed "$((300 + seed))" --stream-pose so3 --pose-frame principal --seed "$seed" \
  --lr 5e-4
