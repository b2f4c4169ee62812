#!/usr/bin/env bash
# Builds the core with AddressSanitizer + UBSan (-DOCTOFUSE_SANITIZE=ON) into its own venv
# (build/sanitize-venv, build dir build/sanitize) and runs the tests under it, libasan
# preloaded into Python. Any sanitizer report aborts the test process (non-zero exit).
#
#   scripts/sanitize.sh [PYTEST ARGS...]     (default: the core's tests, ~5-10 min idle)
set -euo pipefail
cd "$(dirname "$0")/.."

venv=build/sanitize-venv
[ -x "$venv/bin/python" ] || python3 -m venv --system-site-packages "$venv"
# what the listed tests import besides the core (the simulator's Open3D, TUM's pillow)
"$venv/bin/python" -c "import numpy, yaml, PIL, scipy, hypothesis, pytest, open3d" 2>/dev/null ||
  "$venv/bin/pip" install -q --disable-pip-version-check numpy pyyaml pillow scipy hypothesis \
    pytest open3d-cpu scikit-build-core pybind11
"$venv/bin/pip" install -q --disable-pip-version-check --no-build-isolation --no-deps \
  --config-settings=cmake.define.OCTOFUSE_SANITIZE=ON --config-settings=build-dir=build/sanitize .

asan=$(g++ -print-file-name=libasan.so)
[ -f "$asan" ] || { echo "sanitize.sh: libasan not found (g++ -print-file-name=libasan.so)"; exit 2; }
# libstdc++ too: Python does not load it, and ASan's __cxa_throw interceptor needs the real
# one at start-up (otherwise the first C++ exception is a CHECK failure)
preload="$asan $(g++ -print-file-name=libstdc++.so.6)"
if [ $# -eq 0 ]; then
  set -- tests/test_bad_input.py tests/test_hardening.py tests/test_native_identity.py \
    tests/test_update_semantics.py tests/test_queries.py tests/test_threads.py \
    tests/test_files.py tests/test_projective.py tests/test_sharded_update.py \
    tests/test_parity.py tests/test_sensor_models.py tests/test_distributed.py \
    tests/test_color_stamps.py tests/test_pipeline.py tests/test_lidar.py \
    tests/test_bounded_ops.py tests/test_dense_trace.py tests/fuzz/test_fuzz_maps.py \
    tests/fuzz/test_fuzz_numbers.py
fi
# leaks: Python keeps most of its objects until exit, so leak reports would be noise
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1
export UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
# the module must be the sanitized one: run from outside the source tree
cd tests
LD_PRELOAD="$preload" "../$venv/bin/python" -c "import octofuse._core as c; print('sanitized core:', c.__file__)"
LD_PRELOAD="$preload" exec "../$venv/bin/python" -m pytest -q -p no:cacheprovider --rootdir=.. \
  "${@/#tests\//}"
