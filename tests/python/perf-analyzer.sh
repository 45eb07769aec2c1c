#!/usr/bin/env bash
# Puts Triton's load tool, perf_analyzer, where the tests can run it against our server: the
# binary of the tritonclient 2.41.0 wheel (the last one that ships it) and the CUDA runtime
# library it links though it uses no GPU (from the nvidia-cuda-runtime-cu12 wheel), unpacked
# once per machine into ${ARANET_PERF_ANALYZER_DIR:-$HOME/.cache/aranet-perf-analyzer}. It also
# needs Debian's libb64-0d (tests/run.sh installs it). Prints the binary's path on stdout; run
# it with LD_LIBRARY_PATH set to the directory beside it, `lib/`.
set -euo pipefail
dir="${ARANET_PERF_ANALYZER_DIR:-$HOME/.cache/aranet-perf-analyzer}"
python="${1:-python3}"
if [ ! -x "$dir/perf_analyzer" ] || [ ! -e "$dir/lib/libcudart.so.12" ]; then
  mkdir -p "$dir/wheels" "$dir/lib"
  "$python" -m pip download --quiet --disable-pip-version-check --no-deps -d "$dir/wheels" \
    tritonclient==2.41.0 nvidia-cuda-runtime-cu12==12.9.79 >&2
  "$python" - "$dir" <<'PY'
import pathlib, sys, zipfile
dir = pathlib.Path(sys.argv[1])
for wheel in (dir / "wheels").glob("*.whl"):
    with zipfile.ZipFile(wheel) as z:
        for name in z.namelist():
            if name.endswith("/bin/perf_analyzer"):
                (dir / "perf_analyzer").write_bytes(z.read(name))
            elif name.endswith("/libcudart.so.12"):
                (dir / "lib" / "libcudart.so.12").write_bytes(z.read(name))
PY
  chmod +x "$dir/perf_analyzer"
  rm -rf "$dir/wheels"
fi
echo "$dir/perf_analyzer"
