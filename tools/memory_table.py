#!/usr/bin/env python3
"""The memory's figures over run folders (`mneme run` outputs), as one Markdown table row.

Usage: python3 tools/memory_table.py LABEL RUN_DIR [RUN_DIR ...]
       python3 tools/memory_table.py --header

Per run (from its summary.json): blocks; redundant blocks (blocks minus environments met);
merges across environments (an episode merged into a block whose majority environment is not
the episode's); false inserts (an episode inserted while a block of its environment existed);
the smallest block purity; success of MPC episodes; success after each environment's first two
visits (a visit is an episode in that environment, episode 0 included); the median switch
detection steps. The row gives medians over runs with the range, and pooled counts.
Standard library only (issue 17 brings `mneme table`).
"""
import json
import statistics
import sys
from pathlib import Path


def figures(run_dir):
    s = json.loads((Path(run_dir) / "summary.json").read_text())
    env_of = {b["block"]: b["env"] for b in s["memory"]["block_envs"]}
    purity = [b["purity"] for b in s["memory"]["block_envs"]]
    cross = false_inserts = 0
    seen_blocks = []  # blocks that exist before each decision
    visits = {}
    late_ok = late_n = mpc_ok = mpc_n = 0
    for e in s["episodes"]:
        env, d = e["env"], e["memory_decision"]
        visits[env] = visits.get(env, 0) + 1
        if e["kind"] == "mpc":
            mpc_n += 1
            mpc_ok += e["success"]
            if visits[env] > 2:
                late_n += 1
                late_ok += e["success"]
        if d["action"] == "merged" and env_of.get(d["block"]) != env:
            cross += 1
        if d["action"] == "inserted" and any(env_of.get(b) == env for b in seen_blocks):
            false_inserts += 1
        if d["action"] == "inserted":
            seen_blocks.append(d["block"])
    return {
        "blocks": s["memory"]["blocks"],
        "redundant": s["metrics"]["redundant_blocks"],
        "cross": cross,
        "false_inserts": false_inserts,
        "min_purity": min(purity),
        "mpc": (mpc_ok, mpc_n),
        "late": (late_ok, late_n),
        "detect": s["metrics"]["switch_detection_steps"]["median"],
    }


def med_range(values, fmt="{:g}"):
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    return f"{fmt.format(statistics.median(values))} ({fmt.format(min(values))}-{fmt.format(max(values))})"


def pooled(pairs):
    ok, n = sum(p[0] for p in pairs), sum(p[1] for p in pairs)
    return f"{100 * ok / n:.0f}% ({ok} of {n})" if n else "-"


HEADER = (
    "| runs | blocks | redundant | merges across envs | false inserts | every block >= 95% pure "
    "| success of MPC episodes | after two visits | switch detection, median steps |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
)


def main(argv):
    if argv[1:] == ["--header"]:
        print(HEADER)
        return 0
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    label, runs = argv[1], [figures(r) for r in argv[2:]]
    pure = sum(r["min_purity"] >= 0.95 for r in runs)
    print(
        f"| {label} ({len(runs)} runs) | {med_range([r['blocks'] for r in runs])} "
        f"| {sum(r['redundant'] for r in runs)} total, {med_range([r['redundant'] for r in runs])} "
        f"| {sum(r['cross'] for r in runs)} | {sum(r['false_inserts'] for r in runs)} "
        f"| {pure} of {len(runs)} | {pooled([r['mpc'] for r in runs])} "
        f"| {pooled([r['late'] for r in runs])} | {med_range([r['detect'] for r in runs])} |"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
