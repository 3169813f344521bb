#!/usr/bin/env python3
"""Two merge rules over the per-output Gaussian-process Bayes factors that `gp_probe` prints.

    cargo run --release -p mneme --example gp_probe -- K RUN_DIR... > probe.txt
    python3 tools/gp_output_rules.py probe.txt [more.txt ...]

Each line of `gp_probe` is one pair (a block of an environment's first K episodes, a
candidate episode) with, per candidate row, each output's log Bayes factor b_j and the log
odds of the two merge rules the memory has (`[memory.same_function] alternative`):

- `sum` (`every_output`, the default): merge when sum_j b_j > 0, i.e. "every output one
  function" against "every output two";
- `some output` (`some_outputs`): prior odds one between "every output one function" and
  "the dynamics differ", the latter spread evenly over the 2^p - 1 non-empty sets of outputs
  that differ; merge when its log odds (`SameFunction::log_odds`, printed by the probe) are
  above 0, so that one output that two functions explain far better decides.

Prints, per rule and per kind of pair (same environment or not), the pairs merged and the
statistic per candidate row, then the pairs of each kind whose lowest output factor is
negative, with every output's factor (nats, whole candidate).
"""
import sys


def pairs(paths):
    for path in paths:
        for line in open(path):
            t = line.split()
            if not t or t[0] == "dir":
                continue
            n = int(t[6])
            per = [float(v) * n for v in t[8].split(",")]
            yield dict(dir=t[0], env=t[1], cand=t[3], same=t[4] == "true", n=n, per=per,
                       some=float(t[9]) * n)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    rows = list(pairs(sys.argv[1:]))
    print("| rule | pairs | merged | per row: min / median / max |")
    print("| --- | --- | --- | --- |")
    rules = [("sum", lambda r: sum(r["per"])), ("some output", lambda r: r["some"])]
    for label, rule in rules:
        for same in (True, False):
            sel = [r for r in rows if r["same"] == same]
            if not sel:
                continue
            stats = sorted(rule(r) / r["n"] for r in sel)
            merged = sum(rule(r) > 0 for r in sel)
            kind = "same environment" if same else "other environments"
            print(f"| {label} | {kind} | {merged} of {len(sel)} | {stats[0]:+.2f} / "
                  f"{stats[len(stats) // 2]:+.2f} / {stats[-1]:+.2f} |")
    for same in (True, False):
        worst = sorted((r for r in rows if r["same"] == same), key=lambda r: min(r["per"]))
        neg = [r for r in worst if min(r["per"]) < 0]
        kind = "same environment" if same else "other environments"
        print(f"\n{kind}: {len(neg)} of {len(worst)} pairs with an output below 0"
              f"{' (the 10 highest lowest outputs)' if not same else ' (the 10 lowest)'}")
        show = neg[:10] if same else neg[-10:]
        for r in show:
            per = " ".join(f"{v:+.1f}" for v in r["per"])
            print(f"  {r['dir']} {r['env']} -> {r['cand']}: {per}")


if __name__ == "__main__":
    main()
