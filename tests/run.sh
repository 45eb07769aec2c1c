#!/usr/bin/env bash
# The test command of the README: builds the Python reference venv if needed, then runs
# every Rust test (unit, integration, doc) against it. Safe to run repeatedly.
set -euo pipefail
cd "$(dirname "$0")/.."

venv=.venv
req=tests/python/requirements.txt
stamp="$venv/.requirements.sha256"
want=$(sha256sum "$req" | cut -d' ' -f1)
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req"
  echo "$want" >"$stamp"
fi
export ARANET_PYTHON="$PWD/$venv/bin/python"

cargo test --workspace --all-targets "$@"
cargo test --workspace --doc
