#!/usr/bin/env bash
# Build times of two checkouts of this repository, side by side on this machine:
#   benches/build-times.sh BEFORE_COMMIT [OUT_DIR]      (default target/bench-build)
# BEFORE_COMMIT is checked out in a worktree (e.g. 37fd5f9, the single crate before the
# workspace); the other side is HEAD, also in its own worktree, so the work tree stays as it
# is. Both share one target directory (TARGET_DIR, default OUT_DIR/target; pass the repository's
# own `target` to reuse its dependencies), so the dependencies they have in common are built
# once. Per side, after a warm `cargo test --workspace --all-targets --no-run`:
#   rest  — one line appended to the REST handler file, then the same command, timed;
#   fps   — one line appended to the FPS file, then the same command, timed.
# Then a cold `cargo build` of `fuzz/` (its own fresh target directory) per side. The appended
# line is `const _: u32 = N;`, a code change that no incremental cache can skip.
# COLD_FUZZ lists the sides whose fuzz crate is built cold (default "before after"; the
# single crate's fuzz build compiles Burn, tonic and axum from nothing).
# Writes OUT_DIR/build-times.md. Run it on an idle machine: it takes the cores for an hour.
set -euo pipefail
cd "$(dirname "$0")/.."
before=${1:?usage: benches/build-times.sh BEFORE_COMMIT [OUT_DIR]}
out=$(realpath -m "${2:-target/bench-build}")
mkdir -p "$out"
export CARGO_TARGET_DIR=${TARGET_DIR:-$out/target} CARGO_TERM_COLOR=never

# The file of the REST handlers and of FPS on each side: the single crate or the workspace.
files_of() {
  if [ -d "$1/crates" ]; then
    echo "crates/serve/src/rest.rs crates/geometry/src/cloud/fps.rs"
  else
    echo "src/serve/rest.rs src/cloud/fps.rs"
  fi
}

# Seconds of wall time `$@` takes in directory $1, its output in $out/logs.
seconds() {
  local dir=$1 name=$2
  shift 2
  local start
  start=$(date +%s%N)
  (cd "$dir" && "$@") >"$out/logs/$name.log" 2>&1
  awk -v ns=$(($(date +%s%N) - start)) 'BEGIN { printf "%.0f", ns / 1e9 }'
}

mkdir -p "$out/logs"
rows=()
for side in before after; do
  tree="$out/tree-$side"
  rev=$([ "$side" = before ] && echo "$before" || git rev-parse HEAD)
  git worktree remove --force "$tree" 2>/dev/null || rm -rf "$tree"
  git worktree add --detach --quiet "$tree" "$rev"
  read -r rest fps <<<"$(files_of "$tree")"
  build=(cargo test --workspace --all-targets --no-run)
  warm=$(seconds "$tree" "$side-warm" "${build[@]}")
  echo "const _: u32 = 1;" >>"$tree/$rest"
  t_rest=$(seconds "$tree" "$side-rest" "${build[@]}")
  echo "const _: u32 = 2;" >>"$tree/$fps"
  t_fps=$(seconds "$tree" "$side-fps" "${build[@]}")
  t_fuzz="not run"
  if [[ " ${COLD_FUZZ:-before after} " == *" $side "* ]]; then
    t_fuzz=$(CARGO_TARGET_DIR="$out/fuzz-$side" seconds "$tree/fuzz" "$side-fuzz" cargo build)
    rm -rf "$out/fuzz-$side"
  fi
  rows+=("| $side ($(git rev-parse --short "$rev")) | $rest | $t_rest | $fps | $t_fps | $t_fuzz | $warm |")
  git worktree remove --force "$tree"
done

{
  echo "Machine: $(nproc) cores, $(uname -m); $(cargo --version)."
  echo
  echo "| side | REST file | after a one-line edit, s | geometry file | after a one-line edit, s | cold fuzz build, s | first (warm-deps) build, s |"
  echo "|---|---|---|---|---|---|---|"
  printf '%s\n' "${rows[@]}"
} | tee "$out/build-times.md"
