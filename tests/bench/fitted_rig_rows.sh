#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# The runtime benchmark's FittedRig rows on a rig file (bench/run_bench.sh
# fits Cesium Man's walk for them; here the C API test's twist-arm rig):
# every row runs at each SIMD level the CPU has, as given and with the
# vertices ordered by driver set (that also with quaternion poses), bench_table.py gives each row with
# correctives its ratio to the same order's LBS alone, and a rig file that
# cannot be read stops the benchmark with its path in the message. Timings
# are not checked (tests never time; bench/ does).
#   fitted_rig_rows.sh SKINFFD_BENCH BENCH_TABLE_PY RIG WORK_DIR
set -euo pipefail
bench=$1 table=$2 rig=$3 work=$4
rm -rf "$work"
mkdir -p "$work"

SKINFFD_BENCH_RIG="$rig" "$bench" --benchmark_filter='^FittedRig/' --benchmark_min_time=0.01 \
  --benchmark_repetitions=3 --benchmark_report_aggregates_only=true \
  --benchmark_out="$work/rows.json" --benchmark_out_format=json >/dev/null 2>"$work/stderr.txt"
python3 "$table" "$work/rows.json" >"$work/table.txt"

python3 - "$rig" "$work/rows.json" "$work/table.txt" <<'PY'
import json, os, re, struct, sys
rig_path, rows_path, table_path = sys.argv[1:]
stem = os.path.splitext(os.path.basename(rig_path))[0]
with open(rows_path) as f:
    rows = json.load(f)["benchmarks"]
medians = {r["run_name"].replace("/real_time", ""): r for r in rows if r.get("aggregate_name") == "median"}
errors = {r["run_name"].replace("/real_time", ""): r.get("error_message", "") for r in rows if r.get("error_occurred")}
names = set(medians) | set(errors)
pattern = re.compile(rf"FittedRig/{re.escape(stem)}/V:(\d+)/K:(\d+)/drivers:(\d+)(/float|/half)?(/ordered)?"
                     r"(/quaternion)?/threads:1/(scalar|avx2|avx512)$")
parsed = [pattern.match(n) for n in names]
if not names or not all(parsed):
    sys.exit(f"unexpected FittedRig row names: {sorted(names)}")
drivers = {int(m[3]) for m in parsed if m[4]}
if len(drivers) != 1 or 0 in drivers:
    sys.exit(f"the rows with correctives should share one non-zero driver count: {sorted(names)}")
D = drivers.pop()
failed = []
for level in ("scalar", "avx2", "avx512"):
    for variant in ("drivers:0", f"drivers:{D}/float", f"drivers:{D}/half", "drivers:0/ordered",
                    f"drivers:{D}/float/ordered", f"drivers:{D}/half/ordered", "drivers:0/ordered/quaternion",
                    f"drivers:{D}/float/ordered/quaternion", f"drivers:{D}/half/ordered/quaternion"):
        name = next((n for n in names if f"/{variant}/threads:1/{level}" in n), None)
        if name is None:
            failed.append(f"missing: {variant} at {level}")
        elif name in errors:
            # Only a level this CPU lacks may be skipped; the portable one always runs.
            if level == "scalar" or "not supported" not in errors[name]:
                failed.append(f"{name}: {errors[name]}")
        elif not medians[name]["vertices/s"] > 0:
            failed.append(f"{name}: no throughput")
with open(table_path) as f:
    table = f.read().splitlines()
for name in medians:
    if f"/drivers:{D}/" not in name:
        continue
    line = next((l for l in table if l.split() and l.split()[0] == name), None)
    if line is None or not re.search(r"\s\d+\.\d\d$", line):
        failed.append(f"bench_table.py gives no x base ratio for {name}: {line!r}")
        continue
    # The ratio is over the same order's (and pose kind's) LBS alone.
    base = name.replace(f"/drivers:{D}/float", "/drivers:0").replace(f"/drivers:{D}/half", "/drivers:0")
    if base in medians:
        expect = medians[base]["vertices/s"] / medians[name]["vertices/s"]
        if abs(float(line.split()[-1]) - expect) > 0.006:
            failed.append(f"{name}: x base {line.split()[-1]}, over {base} {expect:.3f}")
if failed:
    sys.exit("\n".join(failed))
print(f"FittedRig rows of {stem}: {len(medians)} ran, {len(errors)} skipped (levels this CPU lacks)")
PY

# A rig file that is not there: the benchmark stops, naming it.
if SKINFFD_BENCH_RIG="$work/missing.rig" "$bench" --benchmark_filter='^FittedRig/' >/dev/null 2>"$work/missing.txt"; then
  echo "the benchmark ran with a missing rig file" >&2
  exit 1
fi
grep -q "missing.rig" "$work/missing.txt" || { echo "the error does not name the file:" >&2; cat "$work/missing.txt" >&2; exit 1; }
