"""Per-row view of the absorptions consolidation made (issue 14 probe; docs/EXPERIMENTS.md).

Reads run folders made by a build with `absorb_rows.patch` applied (`git apply`), which
appends every retest of consolidation to the file named by MNEME_PROBE (here
`<run folder>.jsonl`): the tested and the absorbing block, their episodes, and per row the
log-density under the absorbing block and under the reference. For every absorption in the
run's `summary.json` it prints the environments of both blocks, whether the tested block was
the episode the same decision had just inserted, and, from its last retest, each fold's mean
log-density difference d (block minus reference, nats per transition) with Vuong's z, and the
mean d over the rows where the arm was within 5 cm of its target (`distance_m` of steps.csv)
and over the others.

    python3 tools/probes/absorb_rows.py RUN_DIR...
"""
import csv
import json
import math
import statistics as st
import sys


def z(v):
    return math.sqrt(len(v)) * st.mean(v) / st.stdev(v)


def mean(v):
    return st.mean(v) if v else float("nan")


def absorptions(summary):
    """(episode, absorbed block, absorbing block) of every absorption, in order."""
    for e in summary["episodes"]:
        for a in (e.get("memory_decision") or {}).get("absorbed") or []:
            words = a["reason"].split()
            yield e["index"], int(words[1]), int(words[5].rstrip(":"))


def main(runs):
    for run in runs:
        summary = json.load(open(f"{run}/summary.json"))
        env = {e["index"]: e["env"] for e in summary["episodes"]}
        dist = {}
        for r in csv.DictReader(open(f"{run}/steps.csv")):
            dist.setdefault(int(r["episode"]), []).append(float(r["distance_m"]))
        tests = [json.loads(line) for line in open(f"{run}.jsonl")]
        for at, src, dst in absorptions(summary):
            t = [t for t in tests if (t["from"], t["into"]) == (src, dst) and t["pooled"] > 0.5
                 and max(t["from_episodes"] + t["into_episodes"]) <= at][-1]
            a = sorted({env[i] for i in t["from_episodes"]})
            b = sorted({env[i] for i in t["into_episodes"]})
            kind = "same " if a == b and len(a) == 1 else "CROSS"
            new = "just inserted" if t["from_episodes"] == [at] else "older"
            d = [x - y for x, y in zip(t["theirs"], t["reference"])]
            first, second, near, far = [], [], [], []
            start = 0
            kept = [t["from_episodes"][k] for k in t["kept"]]
            for ep, n in zip(kept, t["lengths"]):
                for i in range(n):
                    (first if i < n // 2 else second).append(d[start + i])
                    (near if dist[ep][i] < 0.05 else far).append(d[start + i])
                start += n
            print(
                f"{run} ep {at:2d}: block {src} {'+'.join(a)} eps {t['from_episodes']} -> "
                f"block {dst} {'+'.join(b)} ({len(t['into_episodes'])} eps) {kind} {new}; "
                f"pooled {mean(d):+.1f} p {t['pooled']:.3f}; first half {mean(first):+.1f} "
                f"z {z(first):+.2f}; second {mean(second):+.1f} z {z(second):+.2f}; "
                f"within 5 cm {mean(near):+.1f} ({len(near)} rows), farther {mean(far):+.1f}"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
