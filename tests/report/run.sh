#!/usr/bin/env bash
# SPDX-License-Identifier: MIT
# `skinffd fit --report-html` renders: fits a set with holdout poses
# (twist-arm-4k) writing the report, checks the page is self-contained (no
# script, nothing it would fetch), has Debian's Chromium (headless) load it
# and dump the DOM it built (the three charts and the tables present, the
# chosen configuration marked, one bar per pose, the summary's worst pose
# the one skinffd eval finds worst), and takes a screenshot
# that must show the charts' colours (check_png.py).
#
#   run.sh SKINFFD TESTS_DATA WORK_DIR
set -euo pipefail
skinffd=$1 tests_data=$2 work=$3
here=$(cd "$(dirname "$0")" && pwd)
browser=$(command -v chromium || true)
if [ -z "$browser" ]; then
  echo "report_html: chromium is not installed (bash .ci/setup --tests installs it)" >&2
  exit 1
fi
rm -rf "$work" && mkdir -p "$work"
examples="$tests_data/twist-arm-4k/examples.json"
"$skinffd" --threads 2 fit "$examples" -o "$work/arm.rig" --report-html "$work/report.html" --refine 1 \
  --report "$work/report.json" \
  >"$work/fit.log" 2>&1 || { cat "$work/fit.log" >&2; exit 1; }

fail() { echo "report_html: $*" >&2; exit 1; }
html="$work/report.html"
grep -qi "<script" "$html" && fail "the page has a script"
grep -Eqi "(src|href)=\"(https?:)?//|@import|url\(" "$html" && fail "the page loads something"

chrome=("$browser" --headless --no-sandbox --disable-gpu --hide-scrollbars --no-first-run --user-data-dir="$work/profile")
"${chrome[@]}" --dump-dom "file://$html" >"$work/dom.html" 2>"$work/chromium.log" || { cat "$work/chromium.log" >&2; exit 1; }
"${chrome[@]}" --window-size=1000,1500 --screenshot="$work/report.png" "file://$html" >>"$work/chromium.log" 2>&1 ||
  { cat "$work/chromium.log" >&2; exit 1; }

# The runtime's own per-pose errors of the rig file (skinffd eval), the
# independent answer to which pose the report's summary must call worst.
"$skinffd" eval "$work/arm.rig" --examples "$examples" --out-dir "$work/eval" >"$work/eval.txt" 2>&1 ||
  { cat "$work/eval.txt" >&2; exit 1; }

python3 - "$work/dom.html" "$examples" "$work/eval.txt" "$work/report.json" <<'PY'
import json, re, sys
dom, manifest = open(sys.argv[1]).read(), json.load(open(sys.argv[2]))
rows = [line.split() for line in open(sys.argv[3]) if re.match(r"\S+\s+(example|holdout)\s", line)]
# The JSON report's per-pose errors are the rig file's, as skinffd eval
# measures them (eval prints 6 digits).
poses = {p["name"]: p for p in json.load(open(sys.argv[4]))["poses"]}
for r in rows:
    if r[0] == "all":
        continue
    p = poses.get(r[0])
    if p is None or p["holdout"] != (r[1] == "holdout") or abs(p["rmse"] - float(r[2])) > 1e-5 * float(r[2]) + 1e-12:
        raise SystemExit(f"report_html: the JSON report's pose {r[0]} is {p}, skinffd eval says {r[1]} RMSE {r[2]}")
    if not p["max_vertex_distance"] >= p["rmse"]:
        raise SystemExit(f"report_html: pose {r[0]}'s farthest vertex is nearer than its RMSE: {p}")
if len(poses) != len([r for r in rows if r[0] != "all"]):
    raise SystemExit(f"report_html: {len(poses)} poses in the JSON report, eval measured {len(rows) - 2}")
worst = max((r for r in rows if r[0] != "all"), key=lambda r: float(r[2]))
if f"Worst pose: <b>{worst[0]}</b>" not in dom:
    raise SystemExit(f"report_html: the summary does not call {worst[0]} (RMSE {worst[2]} by skinffd eval) the worst pose")
def need(pattern, what):
    if not re.search(pattern, dom):
        raise SystemExit(f"report_html: the rendered page has no {what}")
need(r'<svg id="selection-curve"', "selection curve")
need(r'<circle id="chosen"', "chosen configuration marker")
need(r'<svg id="pose-errors"', "per-pose error chart")
need(r'<table id="stages"', "stage table")
need(r'<table id="drivers"', "driver table")
poses = manifest["examples"] + manifest.get("holdout", [])
bars = len(re.findall(r'<rect x="[0-9.]+" y="[0-9.]+" width="[0-9.]+" height="15" fill="#(3567a8|2e9e6b)"', dom))
if bars != len(poses):
    raise SystemExit(f"report_html: {bars} pose bars for {len(poses)} poses")
holdout = len(re.findall(r'height="15" fill="#2e9e6b"', dom))
if holdout != len(manifest.get("holdout", [])):
    raise SystemExit(f"report_html: {holdout} holdout bars for {len(manifest.get('holdout', []))} holdout poses")
for pose in poses:
    if f">{pose['name']}<" not in dom:
        raise SystemExit(f"report_html: pose {pose['name']} is not labelled")
print(f"report_html: DOM has the charts and tables, {bars} pose bars, {worst[0]} called the worst pose")
PY
# The marker red, the examples' blue, the holdout's green, each on screen.
python3 "$here/check_png.py" "$work/report.png" 0.04 c0392b=50 3567a8=2000 2e9e6b=500
echo "report_html: the report renders in Chromium ($work/report.png)"
