#!/usr/bin/env python3
"""Pooled calibration over runs: reads each RUN_DIR/calibration.json (written by `mneme run` and
`mneme calibrate`) and prints, per calibration method, the coverage and NLL over all the later
same-environment rows and over all the other-environment rows, weighted by rows, with the
range of kappa and of the per-study joint 90% coverage.

Usage: python3 tools/calibration_table.py RUN_DIR [RUN_DIR ...]   (standard library only)
"""
import json
import sys
from pathlib import Path


def main(dirs):
    if not dirs:
        print(__doc__, file=sys.stderr)
        return 2
    pooled = {}
    for d in dirs:
        study = json.loads((Path(d) / "calibration.json").read_text())
        for env in study["envs"]:
            for m in env["methods"]:
                for part in ("later", "other"):
                    e = m[part]
                    if not e:
                        continue
                    a = pooled.setdefault((m["method"], part), {
                        "rows": 0, "ell": 0.0, "nll": 0.0, "cov": None, "kappa": [], "each": []})
                    n = e["rows"]
                    a["rows"] += n
                    a["ell"] += n * e["mahalanobis_coverage_90"]
                    a["nll"] += n * e["nll"]
                    c90 = e["coverage"]["90"]
                    a["cov"] = [x + n * v for x, v in zip(a["cov"] or [0.0] * len(c90), c90)]
                    a["kappa"].append(m["scale"])
                    a["each"].append(e["mahalanobis_coverage_90"])
    print("| method | rows | kappa (range) | joint 90% ellipsoid, pooled (per study) "
          "| 90% per output, pooled | NLL per row |")
    print("| --- | --- | --- | --- | --- | --- |")
    for (method, part), a in sorted(pooled.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        n = a["rows"]
        per_output = " ".join(f"{c / n:.2f}" for c in a["cov"])
        print(f"| {method}, {part} | {n} | {min(a['kappa']):.2f}-{max(a['kappa']):.2f} "
              f"| {a['ell'] / n:.2f} ({min(a['each']):.2f}-{max(a['each']):.2f}) "
              f"| {per_output} | {a['nll'] / n:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
