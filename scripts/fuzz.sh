#!/usr/bin/env bash
# Long fuzz runs of the targets in tests/fuzz/ (the test suite runs them with 60 examples).
#
#   scripts/fuzz.sh [-n EXAMPLES] [-c CORPUS] [-t SECONDS] [-m MEMORY_MB] [TARGET...]
#
# TARGETs: from_bytes load npz ply hokuyo carmen tum octomap_graph octomap_log pcd lzf kitti
# pgm tiff slambook numbers datasets map_ops tree_kinds (default: all; datasets is
# tests/fuzz/test_datasets_fuzz.py: intrinsics, poses, trajectories, folders, configs; it
# keeps no inputs of its own; map_ops and tree_kinds run every operation on whole maps on
# mutated trees, each case in a child process under its own time and memory limit:
# tests/fuzz/test_fuzz_map_ops.py). Each runs in its own
# process with EXAMPLES random (not derandomised) examples (default 100000), under a
# memory limit (default 4096 MB: an unbounded allocation fails instead of swapping) and a
# time limit (default 10800 s: a hang ends the run; a run whose examples were still starting
# when the limit hit is reported as "time limit reached" with the examples counted so far,
# every 100th in CORPUS/count-TARGET.txt). Per target CORPUS (default
# fuzz-corpus/) gets TARGET.log; an example that raises anything but the documented errors
# is kept in CORPUS/failures/ (input and traceback; hypothesis prints the shrunk example in
# the log); when the process dies (a crash, exit >= 128) or hangs, the input it was running
# is copied to CORPUS/crashes/. The exit code is non-zero if any target failed.
set -uo pipefail
cd "$(dirname "$0")/.."

examples=100000 corpus=fuzz-corpus seconds=10800 memory_mb=4096
while getopts "n:c:t:m:" opt; do
  case $opt in
    n) examples=$OPTARG ;; c) corpus=$OPTARG ;; t) seconds=$OPTARG ;; m) memory_mb=$OPTARG ;;
    *) sed -n '2,21p' "$0"; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(from_bytes load npz ply hokuyo carmen tum octomap_graph
                                     octomap_log pcd lzf kitti pgm tiff slambook numbers datasets
                                     map_ops tree_kinds)
python=${PYTHON:-python3}
declare -A tests=(
  [from_bytes]=tests/fuzz/test_fuzz_maps.py::test_from_bytes
  [load]=tests/fuzz/test_fuzz_maps.py::test_load
  [npz]=tests/fuzz/test_fuzz_captures.py::test_npz
  [ply]=tests/fuzz/test_fuzz_captures.py::test_ply
  [hokuyo]=tests/fuzz/test_fuzz_captures.py::test_hokuyo
  [carmen]=tests/fuzz/test_fuzz_captures.py::test_carmen
  [tum]=tests/fuzz/test_fuzz_captures.py::test_tum
  [octomap_graph]=tests/fuzz/test_fuzz_octomap_scans.py::test_octomap_graph
  [octomap_log]=tests/fuzz/test_fuzz_octomap_scans.py::test_octomap_log
  [pcd]=tests/fuzz/test_fuzz_pointclouds.py::test_pcd
  [lzf]=tests/fuzz/test_fuzz_pointclouds.py::test_lzf
  [kitti]=tests/fuzz/test_fuzz_pointclouds.py::test_kitti
  [pgm]=tests/fuzz/test_fuzz_depth_images.py::test_pgm
  [tiff]=tests/fuzz/test_fuzz_depth_images.py::test_tiff
  [slambook]=tests/fuzz/test_fuzz_depth_images.py::test_slambook
  [numbers]=tests/fuzz/test_fuzz_numbers.py::test_numeric_entry_points
  [datasets]=tests/fuzz/test_datasets_fuzz.py
  [map_ops]=tests/fuzz/test_fuzz_map_ops.py::test_map_ops
  [tree_kinds]=tests/fuzz/test_fuzz_map_ops.py::test_tree_kinds
)
mkdir -p "$corpus/crashes"
corpus=$(cd "$corpus" && pwd)
status=0
for target in "${targets[@]}"; do
  test=${tests[$target]:-}
  if [ -z "$test" ]; then echo "unknown target $target (known: ${!tests[*]})"; exit 2; fi
  start=$(date +%s)
  rm -f "$corpus/count-$target.txt"
  (
    ulimit -v $((memory_mb * 1024))
    OCTOFUSE_FUZZ_EXAMPLES=$examples OCTOFUSE_FUZZ_CORPUS=$corpus \
      exec timeout --signal=KILL "$seconds" "$python" -m pytest -q -p no:cacheprovider \
      -W ignore::DeprecationWarning --hypothesis-show-statistics "$test"
  ) >"$corpus/$target.log" 2>&1
  rc=$?
  took=$(( $(date +%s) - start ))
  counted=$(cat "$corpus/count-$target.txt" 2>/dev/null || echo 0)
  # the newest sign of progress: the input being run, or the count (every 100 examples)
  newest=$(stat -c %Y "$corpus/last-$target.bin" "$corpus/count-$target.txt" 2>/dev/null |
           sort -n | tail -1)
  if [ $rc -eq 0 ]; then
    result="ok"
  elif [ $rc -eq 137 ] && [ "$took" -ge $((seconds - 5)) ] &&
       [ $(( $(date +%s) - ${newest:-0} )) -lt 120 ]; then
    # the time limit, with examples still starting: a budget spent, not a hang
    result="time limit reached, examples still running: ended, no failure (>= $counted examples counted)"
    [ -n "$(ls "$corpus/failures/$target"-* 2>/dev/null)" ] && { result="$result, but see $corpus/failures/"; status=1; }
  elif [ $rc -ge 124 ]; then  # killed by a signal, or by timeout (124, 137)
    last="$corpus/last-$target.bin"
    keep="$corpus/crashes/$target-$(sha1sum "$last" 2>/dev/null | cut -c1-12).bin"
    [ -f "$last" ] && cp "$last" "$keep"
    result="CRASH or HANG (exit $rc), input kept in $keep"
    status=1
  else
    result="FAILED (exit $rc): see $corpus/$target.log and $corpus/failures/"
    status=1
  fi
  # what hypothesis really ran (a test can stop early: search space exhausted, too many
  # invalid examples, a failure); datasets has several tests, one line each
  ran=$(awk '/during [a-z]+ phase/ {gen = /generate phase/}
    gen && /passing examples/ {p += $2; f += $5; i += $8}
    gen && /passing, .* failing, and .* invalid/ {p += $2; f += $4; i += $7}
    END {printf "generate phase: %d passing, %d failing, %d invalid", p, f, i}' "$corpus/$target.log")
  stops=$(grep -Eo 'Stopped because .*' "$corpus/$target.log" | sort | uniq -c | tr -s ' ' | paste -sd';' -)
  echo "$target: $examples examples asked ($ran; ${stops:-no stop reason logged}; counted" \
    "by the harness: >= $counted), $took s: $result"
done
exit $status
