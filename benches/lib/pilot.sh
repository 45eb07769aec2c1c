# The training pilots' shared steps (sourced by benches/pose_pilot.sh and benches/arch_pilot.sh).

# pilot_eval RUNS_DIR PARTS_PER_FAMILY "EXTRA_FLAGS" TABLE...: every run's chosen epoch
# (RUNS_DIR/*/best) on the val parts under each TABLE ("POSE CUT NOISE"); two evaluations at a
# time, one thread each. Reports in RUNS_DIR/eval/<run>-<pose>/.
pilot_eval() {
  local runs parts extra best run table pose cut noise
  runs=$(realpath -m "$1")
  parts=$2
  read -r -a extra <<<"$3"
  shift 3
  mkdir -p "$runs/eval"
  local jobs=()
  for best in "$runs"/*/best; do
    run=$(basename "$(dirname "$best")")
    for table in "$@"; do
      read -r pose cut noise <<<"$table"
      RAYON_NUM_THREADS=1 target/release/aranet eval --model "$best" --dataset stream \
        --split val --parts-per-family "$parts" --resilience-samples 0 --pose "$pose" \
        --cut "$cut" --noise "$noise" "${extra[@]}" --out "$runs/eval/$run-$pose" \
        >"$runs/eval/$run-$pose.log" 2>&1 &
      jobs+=($!)
      if [ ${#jobs[@]} -ge 2 ]; then wait "${jobs[0]}"; jobs=("${jobs[@]:1}"); fi
    done
  done
  wait
}

# pilot_train OUT EPOCHS TRAIN_FLAGS...: resumes OUT exactly when it has a checkpoint, else
# starts it with TRAIN_FLAGS; either way under the pilots' learning-rate plan (EPOCHS of 250
# steps, decays at 60 % and 90 %) on one Rayon thread, so two runs share two cores.
pilot_train() {
  local out=$1 epochs=$2
  shift 2
  local plan=(--epochs "$epochs" --lr-decay-at 0.6,0.9 --lr-gamma 0.25 --alpha-at 0.0001,0.0001)
  export RAYON_NUM_THREADS=1
  if [ -f "$out/checkpoint/state.json" ]; then
    exec target/release/aranet train --resume --out "$out" "${plan[@]}"
  fi
  exec target/release/aranet train "$@" --epoch-samples 2000 --batch 8 --weight-decay 0 \
    --no-adversarial --hole-weight 0.5 --hole-lr 1e-3 --emd-weight 0.2 --val-samples 96 \
    "${plan[@]}" --out "$out"
}
