#!/usr/bin/env bash
# The test command of the README: builds the Python reference venvs if needed, then runs
# every Rust test (unit, integration, doc) against them. Safe to run repeatedly.
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian packages the tests drive: promtool (prometheus) checks /metrics, headless Chromium
# draws the web viewer (tests/it/serve_viewer.rs), libb64 is a library of Triton's
# perf_analyzer (tests/it/serve_oip.rs). Installed when missing and apt-get can.
missing=()
command -v promtool >/dev/null || missing+=(prometheus)
command -v chromium >/dev/null || missing+=(chromium)
ldconfig -p 2>/dev/null | grep -q 'libb64\.so\.0d' || missing+=(libb64-0d)
# Root is needed for that alone; as another user, install them first or the tests that drive
# them fail, so stop here and say how.
if [ ${#missing[@]} -gt 0 ]; then
  if command -v apt-get >/dev/null && [ "$(id -u)" = 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "tests/run.sh: the tests need ${missing[*]} (promtool checks /metrics, chromium draws" >&2
    echo "the viewer, libb64-0d serves perf_analyzer); install them once, e.g. as root:" >&2
    echo "apt-get install ${missing[*]}" >&2
    exit 1
  fi
fi
python3 -m venv --help >/dev/null 2>&1 || {
  echo "tests/run.sh: python3's venv module is missing (Debian: apt-get install python3-venv)" >&2
  exit 1
}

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

# PyTorch (parity tests, benchmarks) lives in a cache venv outside the clone: its PyPI wheel is
# the CUDA build, about 5 GB, installed once per machine.
ARANET_TORCH_PYTHON=$(tests/python/torch-venv.sh)
export ARANET_TORCH_PYTHON

# Triton's perf_analyzer (a binary of an older tritonclient wheel), once per machine.
ARANET_PERF_ANALYZER=$(tests/python/perf-analyzer.sh "$venv/bin/python")
export ARANET_PERF_ANALYZER

cargo test --workspace --all-targets "$@"
cargo test --workspace --doc
