#!/usr/bin/env bash
# Build the C++ core, its GoogleTest suite and the random-input driver of the alignment
# (cpp/fuzz) with AddressSanitizer and UndefinedBehaviorSanitizer (-DDENSEVO_SANITIZE=ON), then
# run them. This is also the build of the generic kernels: -DDENSEVO_SIMD=OFF leaves the AVX2
# kernels out (simd/dispatch.hpp), so the tests check the code every other CPU runs. Any sanitizer report, failed test or broken result contract ends the script with a
# non-zero status.
#
#   scripts/sanitize.sh [--short | --long] [--build-dir DIR] [--jobs N] [--seed S]
#
#   --short      (default) CI mode: the alignment's C++ tests and 2000 random alignments with frames up to
#                64x64, under two minutes of running time on two cores once the build exists.
#   --long       all C++ tests, then 3 x 20000 random alignments with frames up to 128x128
#                (about 20 minutes on two cores); see docs/errors.md.
#   --build-dir  build folder (default: $DENSEVO_SANITIZE_BUILD_DIR or /tmp/densevo-sanitize).
#   --jobs       parallel build jobs (default 2).
#   --seed       first seed of the random alignments (default 1).
#
# Environment: PYTHON names the interpreter whose site-packages provide the cmeel-eigen wheel
# (default: python3 on PATH); CMAKE_GENERATOR is honoured (Ninja is used when available).
set -euo pipefail

mode=short
jobs=2
seed=1
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
build="${DENSEVO_SANITIZE_BUILD_DIR:-/tmp/densevo-sanitize}"

while [[ $# -gt 0 ]]; do
  case "$1" in
    --short) mode=short ;;
    --long) mode=long ;;
    --build-dir) build="$2"; shift ;;
    --jobs) jobs="$2"; shift ;;
    --seed) seed="$2"; shift ;;
    -h|--help) sed -n '2,23p' "$0"; exit 0 ;;
    *) echo "sanitize.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
  esac
  shift
done

python="${PYTHON:-$(command -v python3 || true)}"
generator=()
if [[ -z "${CMAKE_GENERATOR:-}" ]] && command -v ninja >/dev/null 2>&1; then
  generator=(-G Ninja)
fi

mkdir -p "$build"
echo "== configure ($mode mode) in $build"
# RelWithDebInfo: optimised like the shipped code (so the vectorised paths are the ones checked)
# with line numbers in the reports.
cmake -S "$repo" -B "$build" "${generator[@]}" \
  -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DDENSEVO_SANITIZE=ON -DDENSEVO_SIMD=OFF -DDENSEVO_BUILD_TESTS=ON -DDENSEVO_BUILD_FUZZ=ON -DDENSEVO_BUILD_PYTHON=OFF \
  ${python:+-DPython_EXECUTABLE="$python"} >"$build/configure.log" 2>&1 \
  || { cat "$build/configure.log" >&2; exit 1; }

# Short mode builds the alignment's tests and the random-input driver only (the Lie group and
# robust-weight suites are pure arithmetic, already run unsanitised, and the slowest to compile
# with instrumentation); long mode builds everything.
targets=()
if [[ "$mode" == short ]]; then
  targets=(--target densevo_fuzz_align test_align test_residuals test_pyramid test_camera test_simd)
fi
echo "== build (-j$jobs)"
cmake --build "$build" -j "$jobs" "${targets[@]}" >"$build/build.log" 2>&1 || { tail -n 60 "$build/build.log" >&2; exit 1; }

# halt_on_error / abort_on_error: the first report fails the run. Leak checking is on; it needs
# ptrace, so where that is not allowed (some containers) LeakSanitizer is switched off with a
# note instead of failing for the wrong reason.
export ASAN_OPTIONS="${ASAN_OPTIONS:-abort_on_error=1:halt_on_error=1:detect_stack_use_after_return=1:strict_init_order=1:check_initialization_order=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
probe="$(ASAN_OPTIONS="$ASAN_OPTIONS:detect_leaks=1" "$build/densevo_fuzz_align" --iterations 1 2>&1 || true)"
if grep -q "LeakSanitizer has encountered a fatal error" <<<"$probe"; then
  echo "note: LeakSanitizer cannot run here (no ptrace); leak checking is off" >&2
  export ASAN_OPTIONS="$ASAN_OPTIONS:detect_leaks=0"
else
  export ASAN_OPTIONS="$ASAN_OPTIONS:detect_leaks=1"
fi

start=$SECONDS
failed=()
echo "== C++ tests"
shopt -s nullglob
tests=("$build"/test_*)
if [[ ${#tests[@]} -eq 0 ]]; then
  echo "sanitize.sh: no test binaries in $build" >&2
  exit 1
fi
for t in "${tests[@]}"; do
  [[ -x "$t" && -f "$t" ]] || continue
  name="$(basename "$t")"
  # A failing test (or a sanitizer report, which aborts it) is reported and the other tests
  # still run, so one run shows everything that is wrong.
  if "$t" --gtest_brief=1 >"$build/$name.log" 2>&1; then
    echo "   $name: $(grep -E '^\[  PASSED  \]' "$build/$name.log" | head -n 1 | sed 's/\[  PASSED  \] //')"
  else
    tail -n 60 "$build/$name.log" >&2
    echo "   $name: FAILED (log: $build/$name.log)" >&2
    failed+=("$name")
  fi
done

echo "== random alignments"
fuzz="$build/densevo_fuzz_align"
if [[ "$mode" == short ]]; then
  runs=("--iterations 2000 --max-size 64 --seed $seed")
else
  runs=()
  for s in "$seed" $((seed + 1)) $((seed + 2)); do
    runs+=("--iterations 20000 --max-size 128 --seed $s")
  done
fi
for args in "${runs[@]}"; do
  # --keep-going: a contract violation is reported with its replay command and the run goes
  # on, so that it cannot hide a memory error in a later case (those abort at once).
  # shellcheck disable=SC2086
  if ! "$fuzz" $args --keep-going; then
    failed+=("densevo_fuzz_align $args")
  fi
done

if [[ ${#failed[@]} -gt 0 ]]; then
  echo "== sanitize.sh $mode: FAILED after $((SECONDS - start)) s: ${failed[*]}" >&2
  exit 1
fi
echo "== sanitize.sh $mode: all clean in $((SECONDS - start)) s of running time (build: $build)"
