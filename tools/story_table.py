#!/usr/bin/env python3
"""The paper's story over runs of its schedule: reads each run folder's summary.json (a folder
holding summary.json, or a sweep's folder of them) and prints, as Markdown rows, how many runs
reach e1 by episode 2, insert a block at the switch to e2 (episode 3) and reach the target in
e2 within two episodes of it (by episode 5), and over every return to a remembered environment
(`metrics.switch_detection_steps`) how many select the remembered block within 2 steps and how
many keep it from there to the episode's end. The other rows of the README's table are
`mneme table`'s.

Usage: python3 tools/story_table.py DIR [DIR ...]   (standard library only)
"""
import json
import sys
from pathlib import Path


def summaries(dirs):
    """Every summary.json under the given folders (each run once), in path order."""
    found = set()
    for d in map(Path, dirs):
        if (d / "summary.json").exists():
            found.add(d / "summary.json")
        else:
            found.update(d.glob("*/summary.json"))
    return [json.loads(p.read_text()) for p in sorted(found)]


def main(dirs):
    runs = summaries(dirs)
    if not runs:
        print(__doc__, file=sys.stderr)
        return 2
    first, inserted, reached, within, stays, returns = 0, 0, 0, 0, 0, 0
    for s in runs:
        eps = s["episodes"]
        if [e["env"] for e in eps[:6]] != ["e1", "e1", "e1", "e2", "e2", "e2"]:
            print(f"seed {s['seed']}: not the paper's schedule", file=sys.stderr)
            return 2
        first += eps[1]["success"] or eps[2]["success"]
        inserted += eps[3]["memory_decision"]["action"] == "inserted"
        reached += eps[4]["success"] or eps[5]["success"]
        for r in s["metrics"]["switch_detection_steps"]["episodes"]:
            returns += 1
            within += r["first_selected"] is not None and r["first_selected"] <= 2
            stays += r["step"] is not None and r["step"] <= 2
    n = len(runs)
    print(f"| e1 reached by episode 2 / the switch to e2 inserts a block | {first} / {n}, "
          f"{inserted} / {n} |")
    print(f"| the new block reaches the target by episode 5 | {reached} / {n} |")
    print(f"| returns whose remembered block is selected within 2 steps | {within} / {returns} |")
    print(f"| ... and stays selected to the episode's end | {stays} / {returns} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
