#!/usr/bin/env python3
"""Converts the printed output of `safeturn bench decision` / `safeturn bench updater` (stdin)
into the bench JSON that `safeturn report --bench-decision/--bench-updater` reads
(docs/report.md, "Bench JSON"). A stopgap until the benches write it with `--json FILE`.

    safeturn bench decision --policy safe-rl,rl | scripts/bench-json.py decision "NOTE" > F.json
    safeturn bench updater | scripts/bench-json.py updater "NOTE" > F.json
"""
import json
import re
import sys


def decision(lines):
    out = {"bench": "decision", "calls": None, "rows": []}
    for line in lines:
        m = re.match(r"decision time per policy call .* (\d+) calls each", line)
        if m:
            out["calls"] = int(m.group(1))
        f = line.split()
        if len(f) == 7 and f[1].isdigit():
            out["rows"].append({
                "policy": f[0], "n_cars": int(f[1]), "n_pedestrians": int(f[2]),
                "pairs": int(f[3]), "decision_us": float(f[4]),
                "median_us": float(f[5]), "p99_us": float(f[6]),
            })
    return out


def updater(lines):
    out = {"bench": "updater", "steps": None, "episodes": None, "rows": []}
    cars = peds = None
    for line in lines:
        m = re.search(r"(\d+) cars \+ (\d+) pedestrian.*?(\d+) episodes x (\d+) steps", line)
        if m:
            cars, peds = int(m.group(1)), int(m.group(2))
            out["episodes"], out["steps"] = int(m.group(3)), int(m.group(4))
        m = re.match(r"\s+(\S+)\s+([\d.]+) µs/step wall, ([\d.?]+) µs/step CPU\s+\(([\d.]+) tracks", line)
        if m:
            out["rows"].append({
                "updater": m.group(1), "n_cars": cars, "n_pedestrians": peds,
                "update_us": float(m.group(2)),
                "update_cpu_us": None if m.group(3) == "?" else float(m.group(3)),
                "tracks_per_step": float(m.group(4)),
            })
    return out


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3) or sys.argv[1] not in ("decision", "updater"):
        sys.exit(__doc__)
    out = (decision if sys.argv[1] == "decision" else updater)(sys.stdin.read().splitlines())
    if not out["rows"]:
        sys.exit(f"no {sys.argv[1]} rows on stdin")
    if len(sys.argv) == 3:
        out["note"] = sys.argv[2]
    json.dump(out, sys.stdout, indent=2, ensure_ascii=False)
    print()
