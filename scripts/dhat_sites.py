#!/usr/bin/env python3
"""Heap blocks of a dhat profile by call site: the innermost frame in one of the project's
crates (or the first named frame), blocks per scan when SCANS is given.

    python3 scripts/dhat_sites.py dhat-heap.json [SCANS]
"""
import json
import re
import sys

OURS = re.compile(r"\b(dock_api|dock_detect|sick_proto|dockd|capture)::")


def site(frames):
    for f in frames:
        if OURS.search(f) and "alloc_profile" not in f:
            # "0xADDR: function (file:line:col)" -> "function (file:line)"
            f = f.split(": ", 1)[-1]
            return re.sub(r":\d+\)$", ")", f)
    return frames[0].split(": ", 1)[-1] if frames else "?"


def main():
    profile = json.load(open(sys.argv[1]))
    scans = float(sys.argv[2]) if len(sys.argv) > 2 else 1.0
    table = profile["ftbl"]
    by_site = {}
    for pp in profile["pps"]:
        s = site([table[i] for i in pp["fs"]])
        blocks, nbytes = by_site.get(s, (0, 0))
        by_site[s] = (blocks + pp["tbk"], nbytes + pp["tb"])
    total = sum(b for b, _ in by_site.values())
    print(f"{total / scans:8.2f} blocks per scan in all")
    for s, (blocks, nbytes) in sorted(by_site.items(), key=lambda kv: -kv[1][0]):
        print(f"{blocks / scans:8.2f} {nbytes / scans:9.0f} B  {s}")


if __name__ == "__main__":
    main()
