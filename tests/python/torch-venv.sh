#!/usr/bin/env bash
# Creates or reuses the PyTorch venv of the parity tests and benchmarks, outside the clone:
# ${ARANET_TORCH_VENV:-$HOME/.cache/aranet-torch}. The requirements are installed only when
# the hash of tests/python/torch-requirements.txt differs from the venv's stamp. Prints the
# venv's python path on stdout (progress goes to stderr).
#
# The CPU wheel index of PyTorch is tried first (a ~200 MB wheel); where that host cannot be
# reached, the default index (PyPI) is used (its torch wheel is the CUDA build, about 5 GB once installed).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
req="$here/torch-requirements.txt"
venv="${ARANET_TORCH_VENV:-$HOME/.cache/aranet-torch}"
stamp="$venv/.requirements.sha256"
want=$(sha256sum "$req" | cut -d' ' -f1)

if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  python3 -m venv "$venv"
  pip=("$venv/bin/pip" install --quiet --disable-pip-version-check --no-input)
  cpu_index=https://download.pytorch.org/whl/cpu
  if "$venv/bin/python" - "$cpu_index" <<'PY' 2>/dev/null; then
import sys, urllib.request
urllib.request.urlopen(sys.argv[1] + "/torch/", timeout=10)
PY
    echo "torch-venv: installing torch from the CPU wheel index" >&2
    torch_pin=$(grep -E '^torch==' "$req")
    "${pip[@]}" --timeout 60 --index-url "$cpu_index" "$torch_pin" >&2
    "${pip[@]}" -r "$req" >&2
  else
    echo "torch-venv: CPU wheel index unreachable; installing torch from PyPI (CUDA build, ~5 GB)" >&2
    "${pip[@]}" -r "$req" >&2
  fi
  echo "$want" >"$stamp"
fi
echo "$venv/bin/python"
