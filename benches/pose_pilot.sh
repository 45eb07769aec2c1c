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
. benches/lib/pilot.sh
if [ "$1" = eval ]; then
  # Every run's chosen epoch under the any-pose table (SO(3), random cut, noise 0.005) and
  # PF-Net's canonical one.
  pilot_eval "$2" "${3:-50}" "" "so3 random 0.005" "canonical viewpoints 0"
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
pilot_train "$runs/$arm-$seed" "$epochs" --init-from models/aranet-rail-fixture \
  --config configs/train/stream-any-pose.toml --stream --stream-seed "$((100 + seed))" \
  --stream-pose so3 --pose-frame "$frame" --seed "$seed" --lr 1e-4
