"""How honest the fixes are over whole simulated operations, in numbers for the README.

Runs N operations of tests/helpers_operation.py (taxi, rests, turns in place, short drives; engine
vibration off / tones / broadband; random, bursty and outage loss up to 20 %; one to three
landmarks, configured or live; navigation and tactical grades), each through the live pipeline,
every published fix measured against the simulated truth. Prints, per grade, loss kind, vibration
and sighting kind: operations, fixes, valid fixes, valid fixes beyond 4 sigma, the worst valid
Mahalanobis distance (position, along and across the fix's ellipse) and heading error (in its
sigma), the per-axis coverage within 1 and 2 sigma (honest: 68.3 % and 95.4 %) and the 2-D
coverage (chi-square(2): honest 39.3 % and 86.5 %), then the rests split and the worst cases.

    .venv/bin/python bench/bench_honesty.py [--n 1000] [--processes 2] [--first-seed 0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]  # this tree's companion, not an installed one

from helpers_operation import (  # noqa: E402
    SIGMA_BOUND,
    SPLIT_WORDS,
    Case,
    Outcome,
    as_dict,
    coverage,
    evaluate_all,
    split_without_loss,
)

GROUPS = (("grade", lambda op: op.grade), ("loss", lambda op: op.loss),
          ("vibration", lambda op: op.vibration), ("sighting", lambda op: op.sighting))


def _worst(values) -> float:
    values = [v for v in values if math.isfinite(v)]
    return max(values) if values else math.nan


def row(label: str, outs: list[Outcome]) -> str:
    fixes = [r for o in outs for r in o.fixes]
    valid = [r for r in fixes if r.valid]
    beyond = sum(not (r.mahalanobis <= SIGMA_BOUND and abs(r.z_heading) <= SIGMA_BOUND) for r in valid)
    cov = coverage(fixes)
    pct = lambda x: f"{100 * x:5.1f}" if math.isfinite(x) else "    -"  # noqa: E731
    return (f"| {label:<22} | {len(outs):5d} | {len(fixes):6d} | {len(valid):6d} | {beyond:6d} "
            f"| {_worst(r.mahalanobis for r in valid):9.2f} | {_worst(abs(r.z_heading) for r in valid):9.2f} "
            f"| {pct(cov['axis_1sigma'])} | {pct(cov['axis_2sigma'])} | {pct(cov['chi2_1sigma'])} "
            f"| {pct(cov['chi2_2sigma'])} |")


def table(outs: list[Outcome]) -> str:
    head = ("| group                  |   ops |  fixes |  valid | >4 sig | worst pos | worst hdg "
            "| 1s ax | 2s ax | 1s 2D | 2s 2D |")
    lines = [head, "|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|", row("all", outs)]
    for name, key in GROUPS:
        for kind in sorted({key(o.op) for o in outs}):
            lines.append(row(f"{name} {kind}", [o for o in outs if key(o.op) == kind]))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="operations to run (default 1000)")
    ap.add_argument("--processes", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + n - 1")
    ap.add_argument("--json", help="also write every fix record and failure here")
    ap.add_argument("--show", type=int, default=15, help="worst failure lines printed (default 15)")
    args = ap.parse_args(argv)
    if args.n < 1 or args.processes < 1:
        ap.error("--n and --processes must be >= 1")
    t0 = time.perf_counter()
    outs = evaluate_all([Case(s) for s in range(args.first_seed, args.first_seed + args.n)], args.processes)
    wall = time.perf_counter() - t0
    print(f"{args.n} operations (seeds {args.first_seed}..{args.first_seed + args.n - 1}) in {wall:.0f} s "
          f"on {args.processes} processes; coverage over every fix with finite sigmas, valid or not:\n")
    print(table(outs))
    failing = [o for o in outs if o.failures]
    kinds = {"valid beyond 4 sigma": ("position beyond", "heading beyond"),
             "rest split or off the truth": SPLIT_WORDS,
             "fix spanning no single rest": ("not inside one true rest",)}
    print(f"\noperations with a failure: {len(failing)} of {len(outs)}")
    for what, words in kinds.items():
        n_ops = sum(any(any(w in line for w in words) for line in o.failures) for o in outs)
        print(f"  {what}: {n_ops} operations")
    split = [o for o in outs if any(w in line for line in o.failures for w in SPLIT_WORDS)]
    twins = [split_without_loss(o) for o in split]
    print(f"  of the {len(split)} with a rest split or off: {twins.count(False)} by loss alone (the lossless "
          f"twin is whole), {twins.count(True)} also without loss, {twins.count(None)} had no loss")
    for o, twin in zip(split, twins, strict=True):
        if twin is False:
            print(f"    by loss alone: {o.op.label()}\n      "
                  + "\n      ".join(line.split("\n")[-1].strip() for line in o.failures
                                    if any(w in line for w in SPLIT_WORDS)))
    beyond = [(max(r.mahalanobis, abs(r.z_heading)), o, r) for o in outs for r in o.fixes if r.valid
              and not (r.mahalanobis <= SIGMA_BOUND and abs(r.z_heading) <= SIGMA_BOUND)]
    worst = sorted(beyond, key=lambda x: -x[0] if math.isfinite(x[0]) else -math.inf)
    seen = set()
    print("\nworst valid fix of each failing operation:")
    for _, o, r in worst:
        if o.op.seed in seen or len(seen) >= args.show:
            continue
        seen.add(o.op.seed)
        print(f"  {o.op.label()}\n      {r.describe()}")
    if args.json:
        Path(args.json).write_text(json.dumps(
            [{"label": o.op.label(), "seed": o.op.seed, "failures": o.failures, "refused": o.refused,
              "fixes": [as_dict(r) for r in o.fixes]} for o in outs], default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
