#!/usr/bin/env python3
"""anon_peak.py - run a command and report each brickrender process's peak
anonymous memory (RssAnon: heap, stacks, caches; not the mapped file's
pages) and the bytes it read from disk.

    anon_peak.py OUT.json -- COMMAND ...

Polls /proc every 20 ms for the command's descendants named brickrender;
the rank comes from OMPI_COMM_WORLD_RANK (0 without mpirun). Writes
{"wall_s": ..., "rc": ..., "ranks": [{"rank", "peak_anon_kib", "peak_rss_kib",
"read_bytes"}]} and prints it.
"""
import json
import os
import subprocess
import sys
import time


def descendants(root):
    kids = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            kids.setdefault(int(fields[1]), []).append(int(d))
        except OSError:
            continue
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        for c in kids.get(p, []):
            out.append(c)
            todo.append(c)
    return out


def status(pid):
    s = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            s[k] = v.strip()
    return s


def main():
    if len(sys.argv) < 4 or sys.argv[2] != "--":
        sys.exit("usage: anon_peak.py OUT.json -- COMMAND ...")
    t0 = time.monotonic()
    proc = subprocess.Popen(sys.argv[3:])
    peak = {}
    while proc.poll() is None:
        for pid in descendants(proc.pid) + [proc.pid]:
            try:
                st = status(pid)
                if st.get("Name") != "brickrender":
                    continue
                rec = peak.setdefault(pid, {"rank": 0, "peak_anon_kib": 0, "peak_rss_kib": 0, "read_bytes": 0})
                if "rank_known" not in rec:
                    with open(f"/proc/{pid}/environ", "rb") as f:
                        for e in f.read().split(b"\0"):
                            if e.startswith(b"OMPI_COMM_WORLD_RANK="):
                                rec["rank"] = int(e.split(b"=")[1])
                    rec["rank_known"] = True
                rec["peak_anon_kib"] = max(rec["peak_anon_kib"], int(st.get("RssAnon", "0 kB").split()[0]))
                rec["peak_rss_kib"] = max(rec["peak_rss_kib"], int(st.get("VmRSS", "0 kB").split()[0]))
                with open(f"/proc/{pid}/io") as f:
                    for line in f:
                        if line.startswith("read_bytes:"):
                            rec["read_bytes"] = max(rec["read_bytes"], int(line.split()[1]))
            except OSError:
                continue
        time.sleep(0.02)
    ranks = sorted(({k: v for k, v in r.items() if k != "rank_known"} for r in peak.values()), key=lambda r: r["rank"])
    res = {"wall_s": round(time.monotonic() - t0, 3), "rc": proc.returncode, "ranks": ranks}
    with open(sys.argv[1], "w") as f:
        json.dump(res, f)
    print(json.dumps(res))
    sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
