#!/usr/bin/env python3
"""The long-run table (README, "Long runs"): time per episode, resident memory and the memory's
quality against episode index, from one `mneme run` folder (summary.json and timing.json).

    python3 tools/long_run_table.py RUN_DIR [--bin 50]

Per bin of episodes: median and largest wall-clock seconds per episode and of the memory
update, resident memory and the allocator's bytes in use (MiB, `rss_mib` and `heap_mib`; the
difference is freed memory the allocator keeps) at the bin's last episode, blocks at its end, inserts and merges
in the bin (a merge "across" joins a block whose first episode was another environment), the
success rate of its MPC episodes, and the merge test's margins: the smallest `effect` (the
test's statistic per transition, the log Bayes factor's for `gp_bayes_factor`) against a block
of the episode's own environment and the largest against another environment's block. The
standard library only.
"""

import argparse
import json
import statistics
import sys
from pathlib import Path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--bin", type=int, default=50, help="episodes per row (default 50)")
    args = parser.parse_args()
    if args.bin < 1:
        parser.error("--bin must be at least 1")
    try:
        summary = json.loads((args.run_dir / "summary.json").read_text())
        timing = json.loads((args.run_dir / "timing.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        print(f"error: {args.run_dir}: {e}", file=sys.stderr)
        return 1
    episodes = summary["episodes"]
    times = {t["episode"]: t for t in timing.get("episodes", [])}
    if not times:
        print(f"error: {args.run_dir}/timing.json has no per-episode timings", file=sys.stderr)
        return 1
    block_env = {}  # block id -> environment of the episode that created it
    print(
        "| episodes | s per episode, median (max) | update s, median (max) | RSS MiB | heap MiB | "
        "blocks | inserts | merges (across) | MPC success | effect, own min / other max |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for start in range(0, len(episodes), args.bin):
        chunk = range(start, min(start + args.bin, len(episodes)))
        inserts = merges = across = mpc = success = 0
        own, other = [], []
        for i in chunk:
            e = episodes[i]
            decision = e["memory_decision"]
            for test in decision.get("tests", []):
                if test["block"] in block_env:
                    same = block_env[test["block"]] == e["env"]
                    (own if same else other).append(test["effect"])
            if decision["action"] == "inserted":
                inserts += 1
                block_env[decision["block"]] = e["env"]
            else:
                merges += 1
                across += block_env.get(decision["block"]) != e["env"]
            if e["kind"] == "mpc":
                mpc += 1
                success += bool(e["success"])
        timed = [times[i] for i in chunk if i in times]
        if timed:
            ep = [t["episode_s"] for t in timed]
            up = [t["update_s"] for t in timed]
            rss, heap = timed[-1].get("rss_mib"), timed[-1].get("heap_mib")
            ep_s = f"{statistics.median(ep):.2f} ({max(ep):.2f})"
            up_s = f"{statistics.median(up):.2f} ({max(up):.2f})"
            rss_s = "-" if rss is None else f"{rss:.0f}"
            heap_s = "-" if heap is None else f"{heap:.1f}"
        else:
            ep_s = up_s = rss_s = heap_s = "-"
        rate = f"{100 * success / mpc:.0f}% ({success} of {mpc})" if mpc else "-"
        own_s = f"{min(own):+.2f}" if own else "-"
        other_s = f"{max(other):+.2f}" if other else "-"
        print(
            f"| {chunk.start}-{chunk.stop - 1} | {ep_s} | {up_s} | {rss_s} | {heap_s} | {len(block_env)} | "
            f"{inserts} | {merges} ({across}) | {rate} | {own_s} / {other_s} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
