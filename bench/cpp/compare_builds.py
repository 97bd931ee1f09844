"""Compare two builds of bench_sequence on the same raw frames, run in interleaved pairs.

    python bench/cpp/export_raw.py ../shared/data/tum_fr1_xyz_first37 /tmp/rawtum37 --frames 37
    python bench/cpp/compare_builds.py OLD/bench_sequence NEW/bench_sequence /tmp/rawtum37 \
        --frames 37 --levels 0 1 2 --pairs 11

Each pair runs both binaries one after the other on the same level (which one goes first
alternates from pair to pair, so that neither always runs on the warmer or the quieter
machine), and the ratio new / old of each phase (prepare, align, total: bench_sequence's
medians per frame, and the process CPU time of the whole run) is taken within the pair. The report gives, per level and phase, the
median ratio over the pairs with its range, the median times of both builds, the iterations
and points each build printed, and the load average before and after the run. A ratio
below 1 means the new build is faster.
"""

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys

PHASES = ("prepare", "align", "total", "cpu")
LINE = re.compile(
    r"median ms/frame prepare (?P<prepare>[\d.]+) align (?P<align>[\d.]+) total (?P<total>[\d.]+); "
    r"iterations (?P<iterations>[\d.]+), finest points (?P<points>\d+)"
)


def run_once(binary: str, raw: str, frames: int, threads: int, level: int, min_gradient: str | None,
             selection: str | None = None) -> dict:
    cmd = [binary, raw, str(frames), str(threads), str(level)]
    if min_gradient is not None or selection is not None:
        cmd.append(min_gradient if min_gradient is not None else "0.025")
    if selection is not None:
        cmd.append(selection)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    m = LINE.search(out)
    if not m:
        raise SystemExit(f"unexpected output of {' '.join(cmd)}:\n{out}")
    result = {k: float(v) for k, v in m.groupdict().items()}
    # The child's CPU time (user + system) for the whole run, frames loaded included: waiting
    # for a core on a loaded machine does not count in it, unlike the wall times.
    result["cpu"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return result


def loadavg() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("old", help="bench_sequence of the reference build")
    ap.add_argument("new", help="bench_sequence of the build under test")
    ap.add_argument("raw", help="folder written by bench/cpp/export_raw.py")
    ap.add_argument("--frames", type=int, default=37)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2], help="finest levels to compare")
    ap.add_argument("--pairs", type=int, default=11, help="interleaved (old, new) pairs per level")
    ap.add_argument("--min-gradient", default=None, help="passed on to bench_sequence (default: its own)")
    ap.add_argument("--new-selection", default=None, choices=("threshold", "adaptive"),
                    help="selection rule of the new build (builds from before the adaptive rule "
                         "know only the threshold; 'threshold' compares like with like)")
    ap.add_argument("--json", default=None, help="also write every run and the summary to this file")
    args = ap.parse_args()
    if args.pairs < 1:
        ap.error("--pairs must be >= 1")

    load_before = loadavg()
    runs: dict[int, list[tuple[dict, dict]]] = {lv: [] for lv in args.levels}
    for p in range(args.pairs):
        for lv in args.levels:
            first_old = p % 2 == 0
            order = (args.old, args.new) if first_old else (args.new, args.old)
            sel = {args.old: None, args.new: args.new_selection}
            a = run_once(order[0], args.raw, args.frames, args.threads, lv, args.min_gradient, sel[order[0]])
            b = run_once(order[1], args.raw, args.frames, args.threads, lv, args.min_gradient, sel[order[1]])
            runs[lv].append((a, b) if first_old else (b, a))
        print(f"pair {p + 1}/{args.pairs} done (load {loadavg()})", file=sys.stderr, flush=True)
    load_after = loadavg()

    summary = {}
    print(f"old: {args.old}\nnew: {args.new}")
    print(f"frames {args.frames} of {args.raw}, {args.threads} thread(s), {args.pairs} interleaved pairs per level")
    print(f"load average (1, 5, 15 min) before: {load_before}; after: {load_after}")
    print("level  phase    median ratio new/old (min-max)   old ms   new ms   (cpu: s per run)")
    for lv in args.levels:
        summary[lv] = {}
        for ph in PHASES:
            ratios = [new[ph] / old[ph] for old, new in runs[lv]]
            old_ms = statistics.median(old[ph] for old, _ in runs[lv])
            new_ms = statistics.median(new[ph] for _, new in runs[lv])
            med = statistics.median(ratios)
            summary[lv][ph] = {"median_ratio": med, "min_ratio": min(ratios), "max_ratio": max(ratios),
                               "old_ms": old_ms, "new_ms": new_ms}
            print(f"{lv:5d}  {ph:8s} {med:6.3f} ({min(ratios):.3f}-{max(ratios):.3f})"
                  f"               {old_ms:6.2f}   {new_ms:6.2f}")
        it_old = statistics.median(old["iterations"] for old, _ in runs[lv])
        it_new = statistics.median(new["iterations"] for _, new in runs[lv])
        pt_old = statistics.median(old["points"] for old, _ in runs[lv])
        pt_new = statistics.median(new["points"] for _, new in runs[lv])
        print(f"{lv:5d}  iterations old {it_old:.1f} new {it_new:.1f}; finest points old {pt_old:.0f} new {pt_new:.0f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "load_before": load_before, "load_after": load_after,
                       "summary": summary, "runs": {str(k): v for k, v in runs.items()}}, f, indent=1)


if __name__ == "__main__":
    main()
