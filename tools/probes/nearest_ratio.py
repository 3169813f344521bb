"""Would a ratio test on the decision's recorded effects place the inserted episodes better?
(issue 14 probe, not kept; docs/EXPERIMENTS.md, "A nearest-block ratio").

Replays each run's decisions from `summary.json` and, for every inserted episode tested
against two or more blocks, merges it instead into the block with the largest mean effect
d1 (nats per transition against the reference) when d1 < 0 and d1 > FRACTION * d2 (d2 the
runner-up's), and that block holds at least MIN_EPISODES: the best block falls short of the
reference by less than FRACTION of what the next best does. Counts the changed decisions
that join the episode's environment (good) and another (bad).

    python3 tools/probes/nearest_ratio.py FRACTION MIN_EPISODES RUN_DIR...
"""
import collections
import sys

from pass_rates import replay, summaries


def main(args):
    if len(args) < 3:
        sys.exit(__doc__)
    fraction, least, runs = float(args[0]), int(args[1]), summaries(args[2:])
    changed = collections.Counter()
    for _, episode, decision, blocks in replay(runs):
        tests = sorted((t for t in decision.get("tests", []) if t["block"] in blocks),
                       key=lambda t: -t["effect"])
        if decision["action"] == "inserted" and len(tests) >= 2:
            (d1, best), d2 = (tests[0]["effect"], tests[0]["block"]), tests[1]["effect"]
            if d1 < 0 and d1 > fraction * d2 and len(blocks[best]) >= least:
                major = collections.Counter(blocks[best]).most_common(1)[0][0]
                changed["good" if major == episode["env"] else "bad"] += 1
    print(f"{len(runs)} runs: {changed['good']} inserts would join their environment's "
          f"block, {changed['bad']} another's")


if __name__ == "__main__":
    main(sys.argv[1:])
