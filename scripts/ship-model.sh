#!/usr/bin/env bash
# Takes a training run to a model directory the service can ship:
#   scripts/ship-model.sh --run RUN_DIR --out MODEL_DIR --name NAME [options]
# 1. the run's chosen epoch (RUN_DIR/best: weights, model.toml, the trained hole gate), renamed;
# 2. its familiarity reference, fitted on val scans of the run's own stream
#    (`aranet fit-familiarity --stream-of RUN_DIR`);
# 3. its calibration (the expected-Gt→Pre interval and, from the answers' latents, the latent
#    map and the failure risk), fitted on val answers (`aranet eval --answers`, then
#    `aranet calibrate --answers`): generated parts turned in SO(3) under a random cut with
#    and without the up hint, PF-Net's canonical viewpoints and single views with and without
#    `pose = canonical`, and with --real the real val shapes turned and canonical;
# 4. with --notes, every evaluation the model card reports and the card itself
#    (benches/model_card.sh, on test parts).
# Options:
#   --version V          the model's version (default: the run's, e.g. epoch-47)
#   --real ROOT          the output of data/real/fetch.py (real val shapes; real test in the card)
#   --notes NOTES.json   the card's prose (benches/model_card.py); without it no card
#   --parts N            val parts per family for the calibration answers (default 50; the
#                        card's test parts per family: CARD_PARTS, see benches/model_card.sh)
#   --stream-points N    points per generated part in every evaluation (default: the stream's)
#   --aranet BIN         the aranet binary (default: builds target/release/aranet)
#   --work DIR           where the intermediate reports go (default: MODEL_DIR.work)
# Every step is a command of the aranet binary; the intermediate reports stay in DIR.
set -euo pipefail
command_line="scripts/ship-model.sh $*"
cd "$(dirname "$0")/.."

usage() { sed -n 2,22p "$0" >&2; exit 2; }
run= out= name= version= real= notes= parts=50 points= exe= work=
while [ $# -gt 0 ]; do
  case "$1" in
    --run) run=$2 ;;
    --out) out=$2 ;;
    --name) name=$2 ;;
    --version) version=$2 ;;
    --real) real=$2 ;;
    --notes) notes=$2 ;;
    --parts) parts=$2 ;;
    --stream-points) points=$2 ;;
    --aranet) exe=$2 ;;
    --work) work=$2 ;;
    *) usage ;;
  esac
  [ $# -ge 2 ] || usage
  shift 2
done
[ -n "$run" ] && [ -n "$out" ] && [ -n "$name" ] || usage
[ -f "$run/best/model.toml" ] || { echo "$run/best/model.toml: no chosen epoch in the run" >&2; exit 1; }
if [ -e "$out" ] && [ -n "$(ls -A "$out")" ]; then
  echo "$out exists and is not empty: ship into a new directory" >&2
  exit 1
fi
if [ -z "$exe" ]; then
  cargo build --release --quiet --bin aranet
  exe=target/release/aranet
fi
work=${work:-$out.work}
mkdir -p "$out" "$work"

# 1. The chosen epoch under its new name.
cp "$run"/best/* "$out/"
sed -i "0,/^name = .*/s//name = \"$name\"/" "$out/model.toml"
if [ -n "$version" ]; then
  sed -i "0,/^version = .*/s//version = \"$version\"/" "$out/model.toml"
fi

# 2. Familiarity.
"$exe" fit-familiarity --model "$out" --stream-of "$run" --out "$work/familiarity" --write \
  >"$work/familiarity.log" 2>&1

# 3. The calibration on val answers.
stream=(--dataset stream --split val --parts-per-family "$parts" --resilience-samples 0
  --no-figures)
[ -n "$points" ] && stream+=(--stream-points "$points")
answers=()
val_eval() {
  local tag=$1
  shift
  "$exe" eval --model "$out" "$@" --out "$work/val-$tag" --answers "$work/val-$tag.jsonl" \
    >"$work/val-$tag.log" 2>&1
  answers+=("$work/val-$tag.jsonl")
}
val_eval so3 "${stream[@]}" --pose so3 --cut random --noise 0.005 --hint none,up
val_eval canonical "${stream[@]}" --cut viewpoints --hint none,canonical --view bare
if [ -n "$real" ]; then
  val_eval real --dataset real --root "$real" --split val --pose so3,canonical --cut random \
    --noise 0.005 --view bare --no-figures
fi
"$exe" calibrate --model "$out" --answers "$(IFS=,; echo "${answers[*]}")" \
  --out "$work/calibration" --write >"$work/calibration.log" 2>&1
cp "$work/calibration/calibration.json" "$out/calibration.json"
cp "$work/calibration/calibration.md" "$out/calibration.md"

# 4. The card.
if [ -n "$notes" ]; then
  flags=${points:+--stream-points $points}
  ARANET="$exe" BUILT_BY="$command_line" CARD_EVAL_FLAGS="$flags" \
    benches/model_card.sh "$out" "$notes" "$work/card" "$real"
fi
echo "shipped $name into $out (reports in $work)"
