#!/usr/bin/env bash
# Runs short sets of the C++ tests of a cross build under an emulator (.ci/run: aarch64 under
# qemu-aarch64). Emulation is 10-50 times slower than native, so each executable runs a filter
# that keeps its fast cases: every contract of the core is still exercised, the long property
# sweeps and the rendering-heavy cases run natively only.
#
#   DENSEVO_QEMU_AARCH64="qemu-aarch64 -L /usr/aarch64-linux-gnu" scripts/run_emulated_tests.sh BUILD_DIR
#
# Exit status non-zero when a test fails or an executable is missing; prints each one's time.
set -euo pipefail
build="${1:?usage: run_emulated_tests.sh BUILD_DIR}"
read -r -a emulator <<<"${DENSEVO_QEMU_AARCH64:-qemu-aarch64 -L /usr/aarch64-linux-gnu}"

# executable -> gtest filter ("*" = all of it). Times under qemu-aarch64 on the 2-core CI
# machine, measured: test_lie 20 s, test_camera 21 s, test_residuals 39 s, test_pyramid 8 s,
# test_robust 6 s, the others below 3 s; test_align in full takes about 4 min, so it runs the
# failure statuses, the thread-count bit-identity, the covariance transport, the geometric term,
# the per-level selection and one known motion.
# ThreadPool.ForkedChildMakesNewWorkers is left out: qemu-user cannot fork a multi-threaded
# process (it aborts with "cpu == current_cpu"), which says nothing about the code.
declare -A filters=(
  [test_simd]="*"
  [test_lie]="*"
  [test_robust]="*"
  [test_camera]="*"
  [test_buffer_cache]="*"
  [test_thread_pool]="-ThreadPool.ForkedChildMakesNewWorkers"
  [test_pyramid]="*"
  [test_residuals]="*"
  [test_align]="Failures.*:Solver.ThreadsGiveBitIdenticalResults:Covariance.*:GeometricTerm.*:Selection.*:*KnownMotion.RecoveredWithoutNoise/0"
)
order=(test_simd test_lie test_robust test_camera test_buffer_cache test_thread_pool test_pyramid test_residuals test_align)

failed=()
for t in "${order[@]}"; do
  exe="$build/$t"
  if [[ ! -x "$exe" ]]; then
    echo "run_emulated_tests: $exe is missing" >&2
    failed+=("$t")
    continue
  fi
  start=$SECONDS
  if "${emulator[@]}" "$exe" --gtest_brief=1 --gtest_filter="${filters[$t]}" >"$build/$t.emulated.log" 2>&1; then
    echo "   $t: $(grep -E '^\[  PASSED  \]' "$build/$t.emulated.log" | sed 's/\[  PASSED  \] //') in $((SECONDS - start)) s (filter ${filters[$t]})"
  else
    tail -n 40 "$build/$t.emulated.log" >&2
    echo "   $t: FAILED after $((SECONDS - start)) s (log: $build/$t.emulated.log)" >&2
    failed+=("$t")
  fi
done
if [[ ${#failed[@]} -gt 0 ]]; then
  echo "run_emulated_tests: FAILED: ${failed[*]}" >&2
  exit 1
fi
