"""Consolidation's absorptions by whether they join two environments, and whether each of the
retest's folds passed (issue 14 probe; docs/EXPERIMENTS.md, "Consolidation by both folds").

Replays each run's decisions from `summary.json` (insertions, merges, absorptions) to know
every block's episodes when it was absorbed, takes a block's environment as its episodes'
majority, and reads each absorption's fold p-values from its recorded reason.

    python3 tools/probes/absorptions.py THRESHOLD RUN_DIR...   (a run folder or a sweep's)
"""
import collections
import re
import sys

from pass_rates import replay, summaries

FOLDS = re.compile(r"p-values ([0-9.]+) \(forward\) and ([0-9.]+) \(backward\)")


def tally(runs, threshold):
    """({("same" | "across", "both folds" | "one fold"): count}, [(seed, episode, p_forward,
    p_backward, absorbed block's episodes, absorbing block's episodes)] across)."""
    counts, across = collections.Counter(), []

    def count(run, episode, absorbed, blocks):
        a, into = blocks[absorbed["block"]], blocks[absorbed["into"]]
        major = [collections.Counter(b).most_common(1)[0][0] for b in (a, into)]
        pf, pb = map(float, FOLDS.search(absorbed["reason"]).groups())
        kind = "same" if major[0] == major[1] else "across"
        both = "both folds" if pf > threshold and pb > threshold else "one fold"
        counts[(kind, both)] += 1
        if kind == "across":
            across.append((run["seed"], episode["index"], pf, pb, len(a), len(into)))

    for _ in replay(runs, count):
        pass
    return counts, across


def main(args):
    if len(args) < 2:
        sys.exit(__doc__)
    runs = summaries(args[1:])
    counts, across = tally(runs, float(args[0]))
    print(f"| absorptions ({len(runs)} runs) | each fold passes | one fold fails |\n"
          "| --- | --- | --- |")
    for kind in ("same", "across"):
        label = "within an environment" if kind == "same" else "across environments"
        print(f"| {label} | {counts[(kind, 'both folds')]} | {counts[(kind, 'one fold')]} |")
    for seed, ep, pf, pb, n, m in across:
        print(f"- seed {seed}, episode {ep}: a block of {n} into one of {m}, fold p-values "
              f"{pf:.3f} (forward) and {pb:.3f} (backward)")


if __name__ == "__main__":
    main(sys.argv[1:])
