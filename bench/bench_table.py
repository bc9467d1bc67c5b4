#!/usr/bin/env python3
# SPDX-License-Identifier: MIT
"""Formats skinffd_bench's JSON (with repetitions) as a compact table.

Medians of vertices/s in millions, the ratio to the plain scalar reference
loop at the same V and K ("x ref"), and to the ozz-style AoS reference of
the same run ("x AoS": AosReference, the field's standard layout written as
ozz-animation's SkinningJob is, AVX2+FMA, one thread, positions + normals),
B/vertex. Both references run in the same binary on the same machine, so no
ratio mixes machines. For V >= 1M: "x36GB" is the fraction of the
issue's machine's 36 GB/s, and "x mem" the data bytes per second moved (the
"data B/vertex" counter: reads and writes, without the outputs'
write-allocate reads, which Memory/copy's streaming stores do not make) as a
fraction of Memory/copy's, a one-thread streaming copy on this machine (above
1 with 2 threads, or where the data sits in cache). "x base": on rows with
correctives (Character, FittedRig), the time per frame over the same rig's
LBS alone (its drivers:0 row; an ordered row's, drivers:0/ordered); on Tangents rows with tangents, the time over
the same rig's positions + normals (its tangents:0 row); both in the same
run. Standard library only.
"""
import json
import re
import sys


def main(path):
    with open(path) as f:
        data = json.load(f)
    med = {}
    for b in data["benchmarks"]:
        if b.get("aggregate_name") != "median" or b.get("error_occurred"):
            continue
        med[b["run_name"].replace("/real_time", "")] = b
    ref, aos = {}, {}
    for name, b in med.items():
        m = re.match(r"(Aos)?Reference/V:(\d+)/K:(\d+)$", name)
        if m:
            (aos if m[1] else ref)[(int(m[2]), int(m[3]))] = b["vertices/s"]
    mem = {name: b["bytes/s"] for name, b in med.items() if name.startswith("Memory/")}
    copy_bw = mem.get("Memory/copy")
    cpu = data.get("context", {})
    print(f"# {cpu.get('host_name', '')}, {cpu.get('num_cpus', '?')} CPUs, "
          f"{data['benchmarks'][0].get('repetitions', '?')} repetitions, medians")
    for name, bw in mem.items():
        print(f"# {name}: {bw / 1e9:.1f} GB/s")
    head = (f"{'benchmark':68} {'Mvert/s':>9} {'x ref':>7} {'x AoS':>6} {'B/vert':>7} "
            f"{'x36GB':>6} {'x mem':>6} {'x base':>6}")
    print(head)
    print("-" * len(head))
    for name, b in med.items():
        m = re.search(r"/V:(\d+)/K:(\d+)", name)
        if not m:
            continue
        V, K = int(m[1]), int(m[2])
        vps = b["vertices/s"]
        r = ref.get((V, K))
        ratio = f"{vps / r:7.2f}" if r else f"{'':7}"
        a = aos.get((V, K))
        ozz = f"{vps / a:6.2f}" if a else f"{'':6}"
        big = V >= 1000000
        dram = f"{b['DRAM']:6.2f}" if big else f"{'':6}"
        own = f"{'':6}"
        if big and copy_bw:
            own = f"{vps * b.get('data B/vertex', b['B/vertex']) / copy_bw:6.2f}"
        # Time over the row's base in the same group, level and threads:
        # with correctives, LBS alone (drivers:0); with tangents, positions
        # + normals (tangents:0).
        over = f"{'':6}"
        base = None
        if "/drivers:" in name and "/drivers:0/" not in name:
            base = med.get(re.sub(r"/drivers:\d+(/tables:\d+)?(/float|/half)?(/ordered)?/",
                                  lambda m: "/drivers:0" + (m[3] or "") + "/", name))
        elif "/tangents:1/" in name:
            base = med.get(name.replace("/tangents:1/", "/tangents:0/"))
        if base:
            over = f"{base['vertices/s'] / vps:6.2f}"
        print(f"{name:68} {vps / 1e6:9.1f} {ratio} {ozz} {b['B/vertex']:7.0f} {dram} {own} {over}")


if __name__ == "__main__":
    main(sys.argv[1])
