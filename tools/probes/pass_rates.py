"""How often the end-of-episode test passes a block, by the block's size and by whether its
environment is the episode's (issue 14 probe; docs/EXPERIMENTS.md).

Replays each run's decisions from `summary.json` (insertions, merges, consolidation's
absorptions) to know every block's episodes when it was tested, takes a block's environment
as its episodes' majority, and counts a test as passed when both of its p-values exceed
THRESHOLD (the config's `memory.held_out_threshold`; a test's other conditions, such as the
tolerance or the both-ways rule, are not replayed). Ideal: every same-environment test
passes and no other-environment test does.

    python3 tools/probes/pass_rates.py THRESHOLD RUN_DIR...   (a run folder or a sweep's)
"""
import collections
import json
import sys
from pathlib import Path

BUCKETS = [(1, "1"), (3, "2-3"), (9, "4-9"), (None, "10+")]


def bucket(n):
    """The size class of a block of n episodes."""
    return next(label for top, label in BUCKETS if top is None or n <= top)


def summaries(dirs):
    """Every summary.json under the given folders (each run once), in path order."""
    found = set()
    for d in map(Path, dirs):
        found.update([d / "summary.json"] if (d / "summary.json").exists()
                     else d.glob("*/summary.json"))
    return [json.loads(p.read_text()) for p in sorted(found)]


def tally(runs, threshold):
    """{(size class, "same" | "other"): [passed, tests]} over every test of every decision."""
    counts = collections.defaultdict(lambda: [0, 0])
    for _, episode, decision, blocks in replay(runs):
        for test in decision.get("tests", []):
            envs = blocks.get(test["block"])
            if not envs:
                continue
            majority = collections.Counter(envs).most_common(1)[0][0]
            key = (bucket(len(envs)), "same" if majority == episode["env"] else "other")
            counts[key][0] += test["p_forward"] > threshold and test["p_backward"] > threshold
            counts[key][1] += 1
    return counts


def replay(runs, before_absorbing=None):
    """Every decision of every run in order, as (run, episode, decision, blocks): `blocks`
    ({block id: its episodes' environments}) is the memory the decision was made in, updated
    once the caller asks for the next (the insertion or merge, then consolidation's
    absorptions, `before_absorbing(run, episode, absorbed, blocks)` called before each)."""
    for run in runs:
        blocks = {}
        for episode in run["episodes"]:
            decision = episode.get("memory_decision")
            if not decision:
                continue
            yield run, episode, decision, blocks
            if decision["action"] == "inserted":
                blocks[decision["block"]] = [episode["env"]]
            else:
                blocks[decision["block"]].append(episode["env"])
            for absorbed in decision.get("absorbed", []):
                if before_absorbing:
                    before_absorbing(run, episode, absorbed, blocks)
                blocks[absorbed["into"]] += blocks.pop(absorbed["block"])


def main(args):
    if len(args) < 2:
        sys.exit(__doc__)
    runs = summaries(args[1:])
    if not runs:
        sys.exit("no summary.json under " + " ".join(args[1:]))
    counts = tally(runs, float(args[0]))
    print(f"| block's episodes ({len(runs)} runs) | same environment passes | "
          "other environment passes |\n| --- | --- | --- |")
    for _, label in BUCKETS:
        same, other = counts[(label, "same")], counts[(label, "other")]
        print(f"| {label} | {same[0]} of {same[1]} | {other[0]} of {other[1]} |")


if __name__ == "__main__":
    main(sys.argv[1:])
