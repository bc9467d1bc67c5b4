#!/usr/bin/env python3
"""check_rig.py SKINFFD_BINARY WORKDIR

Checks `skinffd` rig files against spec_rig.py, a reader and evaluator
written from docs/rig-file.md alone:

1. fits the twist-arm set three ways (default; linear 1x3x1 Bernstein
   without refinement; no FFD);
2. verifies each rig's structure independently (header fields, checksums,
   layout, weights) and against the rest glTF it was fitted from;
3. runs `skinffd eval` at the set's poses and compares its OBJs (positions
   and normals) with spec_rig.evaluate, positions relative to the rest
   mesh's bounding-box diagonal.

It also runs probes, because the twist-arm poses move one Euler coordinate
of one joint and never reach what the spec leaves open or states only in
passing: quaternion (+ translation) poses, Euler angles beyond 90 and 180
degrees, "#k" joint names, a rig with swing/twist drivers on two joints
and two lattices (fitted to a small example set this script writes), and
copies of the FFD rigs whose lattice covers only half the arm. Every
comparison, probes included, must agree within the tolerance for exit
status 0.

Tolerance: 1e-5 of the diagonal. The runtime evaluates in float32 (unit
roundoff 6e-8); the twist-arm is ~2 units long with coefficients below ~2
per radian, so its rounding is of order 1e-7 of the diagonal. 1e-5 leaves
two orders of margin while a wrong formula (a basis index off by one, a
transposed matrix, the wrong Euler branch) shows up at 1e-3 or more.
Both sides use the same quantised weights, so weight quantisation does not
enter the difference.

Normals (eval's `vn` lines against spec_rig's first-order FFD normals):
2e-4 radians. The runtime keeps rest normals as 16-bit components (a
rounding of 3e-5 each), and the largest angle measured was 1.9e-5 rad; the
first-order correction's sign flipped (n + G^T n) gave 0.06 to 2.4 rad.
"""

import base64
import json
import math
import os
import re
import shutil
import struct
import subprocess
import sys
import zlib

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import spec_rig as S  # noqa: E402

# The shared data folder: SKINFFD_SHARED_DATA, else ../shared/data beside
# the project (as CI lays it out).
DATA = os.path.join(os.environ.get("SKINFFD_SHARED_DATA",
                                   os.path.join(os.path.dirname(os.path.abspath(__file__)), "../../../shared/data")),
                    "twist-arm")
MANIFEST = os.path.join(DATA, "examples.json")
TOLERANCE = 1e-5
NORMAL_TOLERANCE = 2e-4  # radians; see the module docstring

# Three fits: the default, a linear Bernstein lattice, no FFD (label, extra fit options).
RIGS = [
    ("arm", []),
    ("arm_linear", ["--ffd-model", "linear", "--lattice", "1x3x1", "--lattice-basis", "bernstein",
                    "--refine", "0"]),
    ("arm_noffd", ["--ffd-solver", "none"]),
]


class Report:
    """Collects pass/fail lines; the exit status is the AND of all checks."""

    def __init__(self):
        self.failures = []

    def check(self, ok, what):
        print("  %s %s" % ("ok  " if ok else "FAIL", what))
        if not ok:
            self.failures.append(what)
        return ok

    def info(self, what):
        print("  info %s" % what)


def run(cmd, cwd=None):
    """Run a command; return stdout, raising with its stderr on failure."""
    p = subprocess.run(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError("%s failed (%d): %s" % (" ".join(cmd), p.returncode, p.stderr.strip()[-2000:]))
    return p.stdout


# ---------------------------------------------------------------------------
# Minimal glTF reading, for cross-checks of what the rig claims to hold
# ---------------------------------------------------------------------------

COMPONENT = {5120: "b", 5121: "B", 5122: "h", 5123: "H", 5125: "I", 5126: "f"}
WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def gltf_load(path):
    with open(path) as f:
        g = json.load(f)
    buffers = []
    for b in g["buffers"]:
        uri = b["uri"]
        if uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            with open(os.path.join(os.path.dirname(path), uri), "rb") as f:
                buffers.append(f.read())
    return g, buffers


def gltf_accessor(g, buffers, index):
    """Rows of an accessor (tuples), honouring byteStride."""
    a = g["accessors"][index]
    bv = g["bufferViews"][a["bufferView"]]
    fmt = COMPONENT[a["componentType"]]
    n = WIDTH[a["type"]]
    size = struct.calcsize("<" + fmt)
    stride = bv.get("byteStride", size * n)
    base = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
    buf = buffers[bv["buffer"]]
    return [struct.unpack_from("<%d%s" % (n, fmt), buf, base + i * stride) for i in range(a["count"])]


def f32(x):
    """Round a double to float32, as the rig stores it."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


# ---------------------------------------------------------------------------
# Structural checks
# ---------------------------------------------------------------------------

def check_structure(rep, path, rig):
    """Header, section table and checksums re-verified here with plain
    struct/zlib (not through spec_rig's parser), plus weight facts."""
    with open(path, "rb") as f:
        data = f.read()
    rep.check(data[:8] == b"SKFDRIG\x1a", "magic 53 4B 46 44 52 49 47 1A")
    major, minor, hsize, fsize, count, tcrc = struct.unpack_from("<HHIQII", data, 8)
    rep.check((major, minor) == (1, 0), "version %d.%d is 1.0" % (major, minor))
    rep.check(hsize == 64, "header size %d" % hsize)
    rep.check(fsize == len(data), "file size field %d == %d bytes" % (fsize, len(data)))
    rep.check(count <= 64, "section count %d <= 64" % count)
    rep.check(not any(data[32:60]), "reserved header bytes 32..59 zero")
    rep.check(zlib.crc32(data[:60]) == struct.unpack_from("<I", data, 60)[0], "header CRC-32 verifies")
    rep.check(zlib.crc32(data[64:64 + 32 * count]) == tcrc, "section table CRC-32 verifies")
    spans = []
    for i in range(count):
        e = 64 + 32 * i
        tag = data[e:e + 4].decode("ascii", "replace")
        flags, off, size, crc, res = struct.unpack_from("<IQQII", data, e + 4)
        good = (zlib.crc32(data[off:off + size]) == crc and off % 64 == 0 and off >= 64 + 32 * count
                and off + size <= len(data) and flags in (0, 1) and res == 0)
        rep.check(good, "%s at %d, %d bytes, flags %d: aligned, in bounds, CRC-32 verifies" % (tag, off, size, flags))
        if tag in ("SKEL", "GEOM", "WGHT", "FFDL"):
            # The spec marks these "required" (FFDL "required when present").
            rep.check(flags & 1 == 1, "%s carries the required flag" % tag)
        spans.append((off, off + size, tag))
    spans.sort()
    overlap = any(a[1] > b[0] for a, b in zip(spans, spans[1:]))
    rep.check(not overlap, "sections do not overlap")
    # "Padding bytes are zero": everything outside header, table and sections.
    cursor, stray = 64 + 32 * count, False
    for start, end, _ in spans + [(len(data), len(data), "")]:
        stray |= any(data[cursor:start])
        cursor = max(cursor, end)
    rep.check(not stray, "bytes between and after sections are zero")

    # Weights: each vertex's K unorm16 weights sum to exactly 65535, so the
    # dequantised weights sum to one; at most K are non-zero by construction,
    # and K itself must respect the fit's --influences default (4).
    k = rig.influences
    worst = max(abs(sum(w for _, w in rig.weights(v)) - 1.0) for v in range(rig.vertex_count))
    most = max(len(rig.weights(v)) for v in range(rig.vertex_count))
    exact = all(sum(rig.weights_raw[v * k:v * k + k]) == 65535 for v in range(rig.vertex_count))
    rep.check(exact, "every vertex's unorm16 weights sum to exactly 65535")
    rep.check(worst < 1e-12, "dequantised weights sum to one (worst |sum-1| = %.1e)" % worst)
    rep.check(1 <= k <= 4 and most <= k,
              "K = %d influences (<= --influences 4), at most %d non-zero per vertex" % (k, most))
    want_enc = 1 if rig.joint_count <= 256 else 2
    rep.check(rig.index_encoding == want_enc, "joint indices u%d (writer rule: u8 when J <= 256)"
              % (8 * rig.index_encoding))
    unused_ok = all(rig.joint_indices[s] == 0 for s, w in enumerate(rig.weights_raw) if w == 0)
    rep.info("unused weight slots give joint 0 as the spec says writers do: %s" % unused_ok)

    if rig.lattices:
        for li, lat in enumerate(rig.lattices):
            stu = [S.lattice_coords(lat, p) for p in rig.positions]
            outside = sum(1 for c in stu if not S.inside(c))
            rep.info("lattice %d: %s %s, %d control points, %d of %d vertices outside"
                     % (li, ("Bernstein", "B-spline")[lat["basis"]], "x".join(map(str, lat["divisions"])),
                        math.prod(S.control_counts(lat)), outside, rig.vertex_count))
        for di, d in enumerate(rig.drivers):
            keys = rig.keys[d["key_offset"]:d["key_offset"] + d["key_count"]]
            rep.info("driver %d: joint %d axis %s coordinate %s, %s model, %d coefficients%s"
                     % (di, d["joint"], "xyz"[d["axis"]],
                        ("euler", "twist", "swing-A", "swing-B")[d["coordinate"]],
                        ("linear", "table")[d["model"]], d["n_coef"],
                        (", keys %s deg" % [round(math.degrees(x), 4) for x in keys]) if keys else ""))
    if rig.report_text is not None:
        try:
            json.loads(rig.report_text)
            rep.check(True, "RPRT is JSON")
        except ValueError:
            rep.check(False, "RPRT is JSON")
    rep.info("sections: %s" % ", ".join(s.tag for s in rig.sections))


def check_against_gltf(rep, rig, gltf_path):
    """The rig's skeleton and geometry against the rest glTF's, to the float32
    the rig stores: an independent check of what each array means."""
    g, bufs = gltf_load(gltf_path)
    node_of_mesh = [n for n in g["nodes"] if "skin" in n][0]
    skin = g["skins"][node_of_mesh["skin"]]
    prim = g["meshes"][node_of_mesh["mesh"]]["primitives"][0]
    pos = gltf_accessor(g, bufs, prim["attributes"]["POSITION"])
    rep.check(len(pos) == rig.vertex_count and all(
        tuple(map(f32, a)) == b for a, b in zip(pos, rig.positions)), "GEOM positions equal glTF POSITION")
    if "NORMAL" in prim["attributes"]:
        nrm = gltf_accessor(g, bufs, prim["attributes"]["NORMAL"])
        same = rig.normals is not None and max(
            math.dist(a, b) for a, b in zip(nrm, rig.normals)) < 1e-6
        rep.check(same, "GEOM normals equal glTF NORMAL")
    if "indices" in prim and rig.triangles is not None:
        idx = [i[0] for i in gltf_accessor(g, bufs, prim["indices"])]
        tris = [tuple(idx[i:i + 3]) for i in range(0, len(idx), 3)]
        rep.check(tris == rig.triangles, "TRIS equal the glTF indices")
    joints = skin["joints"]
    rep.check(len(joints) == rig.joint_count, "joint count %d equals the skin's" % rig.joint_count)
    ibms = gltf_accessor(g, bufs, skin["inverseBindMatrices"])
    ok_names = ok_trs = ok_ibm = ok_parent = True
    for j in range(rig.joint_count):
        si = rig.skin_indices[j] if rig.skin_indices is not None else j
        node = g["nodes"][joints[si]]
        ok_names &= rig.names is None or rig.names[j] == node.get("name")
        ok_trs &= all(f32(a) == b for a, b in zip(node.get("translation", [0, 0, 0]), rig.rest_t[j]))
        ok_trs &= all(f32(a) == b for a, b in zip(node.get("rotation", [0, 0, 0, 1]), rig.rest_q[j]))
        ok_trs &= all(f32(a) == b for a, b in zip(node.get("scale", [1, 1, 1]), rig.rest_s[j]))
        # glTF matrices are column-major 4x4; the rig's are row-major 3x4.
        m = ibms[si]
        ok_ibm &= all(abs(m[c * 4 + r] - rig.inverse_binds[j][r][c]) <= 1e-7 for r in range(3) for c in range(4))
        # Parent joint in the glTF (the node whose children include this one).
        parent_node = [i for i, n in enumerate(g["nodes"]) if joints[si] in n.get("children", [])]
        want = -1
        if parent_node and parent_node[0] in joints:
            want = [k for k in range(rig.joint_count)
                    if joints[rig.skin_indices[k] if rig.skin_indices else k] == parent_node[0]][0]
        ok_parent &= rig.parents[j] == want
    rep.check(ok_names, "NAME names equal the joint nodes' names (via skin indices)")
    rep.check(ok_trs, "SKEL rest translation/rotation/scale equal the joint nodes'")
    rep.check(ok_ibm, "SKEL inverse binds equal the skin's (column-major 4x4 -> row-major 3x4)")
    rep.check(ok_parent, "SKEL parents follow the glTF hierarchy")
    ident = all(abs(rig.parent_offsets[j][r][c] - (r == c)) < 1e-7
                for j in range(rig.joint_count) for r in range(3) for c in range(4))
    rep.info("parent offsets all identity (no non-joint nodes between joints here): %s" % ident)


# ---------------------------------------------------------------------------
# Evaluation comparison
# ---------------------------------------------------------------------------

ROW = re.compile(r"^(\S+)\s+(example|holdout)\s+(\S+)\s+(\S+)\s*$")


def normal_angle(a, b):
    """Angle in radians between two unit vectors (atan2: accurate near 0)."""
    cross = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    return math.atan2(math.hypot(*cross), sum(x * y for x, y in zip(a, b)))


def compare_eval(rep, binary, rig_path, rig, manifest_path, out_dir, label):
    """`skinffd eval` vs spec_rig.evaluate at every pose of a manifest.
    Returns the largest vertex distance relative to the rest diagonal and
    the largest angle between normals (radians; 0 for a rig without)."""
    if os.path.isdir(out_dir):
        shutil.rmtree(out_dir)
    stdout = run([binary, "eval", rig_path, "--examples", manifest_path, "--out-dir", out_dir])
    cli_rmse = {m.group(1): float(m.group(3)) for m in map(ROW.match, stdout.splitlines())
                if m and m.group(1) != "all"}
    manifest = S.load_manifest(manifest_path)
    base = os.path.dirname(manifest_path)
    diag = S.bbox_diagonal(rig.positions)
    worst = worst_angle = 0.0
    for e in manifest["examples"] + manifest.get("holdout", []):
        pose = S.pose_from_manifest(rig, manifest, e["pose"])
        mine, normals, _ = S.evaluate(rig, pose, with_normals=True)
        cli = S.read_obj_positions(os.path.join(out_dir, e["name"] + ".obj"))
        if not rep.check(len(cli) == rig.vertex_count, "%s/%s: OBJ has %d vertices" % (label, e["name"], len(cli))):
            continue
        d = max(math.dist(a, b) for a, b in zip(mine, cli)) / diag
        worst = max(worst, d)
        # RMSE against the example mesh, mine vs the CLI's printed one: they
        # may differ by at most the RMS of mine - cli <= the max difference.
        target = S.read_obj_positions(os.path.join(base, e["mesh"]))
        rmse = math.sqrt(sum(math.dist(a, b) ** 2 for a, b in zip(mine, target)) / len(target))
        rmse_ok = e["name"] in cli_rmse and abs(rmse - cli_rmse[e["name"]]) <= max(TOLERANCE * diag, 1e-5 * rmse)
        # Normals: eval writes the runtime's as `vn` lines exactly when the rig has them.
        cli_normals = S.read_obj_normals(os.path.join(out_dir, e["name"] + ".obj"))
        if normals is None:
            normals_ok, angle = not cli_normals, 0.0
        else:
            normals_ok = len(cli_normals) == len(normals) and all(abs(math.hypot(*n) - 1) < 1e-9 for n in normals)
            angle = max(normal_angle(a, b) for a, b in zip(normals, cli_normals)) if normals_ok else math.inf
            normals_ok = normals_ok and angle <= NORMAL_TOLERANCE
        worst_angle = max(worst_angle, angle)
        rep.check(d <= TOLERANCE and rmse_ok and normals_ok,
                  "%s/%-16s max |x_spec - x_eval| = %.2e of diagonal; RMSE to its mesh %.6g (eval %.6g); "
                  "normals within %.2e rad (%d vn)"
                  % (label, e["name"], d, rmse, cli_rmse.get(e["name"], float("nan")), angle, len(cli_normals)))
    return worst, worst_angle


# ---------------------------------------------------------------------------
# Probe example sets written into WORKDIR
# ---------------------------------------------------------------------------

def link_data(folder, names):
    os.makedirs(folder, exist_ok=True)
    for n in names:
        dst = os.path.join(folder, n)
        if not os.path.exists(dst):
            try:
                os.symlink(os.path.join(DATA, n), dst)
            except OSError:
                shutil.copy(os.path.join(DATA, n), dst)


def quat_deg(x, y, z):
    return list(S.quat_from_euler(math.radians(x), math.radians(y), math.radians(z)))


def write_pose_probe(workdir):
    """Poses the twist-arm set does not exercise; targets are the rest mesh
    (only needed because eval prints an RMSE)."""
    folder = os.path.join(workdir, "probe_poses")
    link_data(folder, ["rest.gltf", "twist_000.obj"])
    poses = [
        # Quaternion poses: which Euler triple does an Euler driver read?
        ("q_twist100", {"forearm": {"rotation": quat_deg(0, 100, 0)}}),
        ("q_x80y120z80", {"forearm": {"rotation": quat_deg(80, 120, 80)}}),
        ("q_x170y20z170", {"forearm": {"rotation": quat_deg(170, 20, 170)}}),
        ("q_mixed", {"forearm": {"rotation": quat_deg(20, 60, -30)}, "upperarm": {"rotation": quat_deg(10, 0, 0)}}),
        ("q_translate", {"forearm": {"rotation": quat_deg(0, 40, 0), "translation": [0.1, 1.0, 0.05]}}),
        # Euler poses: wrapping past 180 degrees, angles past 90, two joints.
        ("e_wrap200", {"forearm": {"euler": [0, 200, 0]}}),
        ("e_neg30", {"forearm": {"euler": [0, -30, 0]}}),
        ("e_x170y20z170", {"forearm": {"euler": [170, 20, 170]}}),
        ("e_mixed", {"forearm": {"euler": [20, 60, -30]}, "upperarm": {"euler": [10, 0, 30]}}),
        # "#k" names entry k of the skin's joints.
        ("skin_index_name", {"#1": {"euler": [0, 50, 0]}}),
    ]
    m = {"format": "skinffd-examples", "version": 1, "rest": "rest.gltf", "angle_unit": "degree",
         "rotation_order": "XYZ", "examples": [{"name": n, "pose": p, "mesh": "twist_000.obj"} for n, p in poses]}
    path = os.path.join(folder, "examples.json")
    with open(path, "w") as f:
        json.dump(m, f, indent=1)
    return path


def write_multi_driver_set(workdir):
    """An example set moving two joints in several coordinates, so that a
    swing-twist fit writes swing and twist drivers on two lattices. The
    targets are the twist-arm sculpts reused: any mesh with the rest's
    vertex count will do, since only eval-vs-spec agreement is checked."""
    folder = os.path.join(workdir, "probe_multi")
    link_data(folder, ["rest.gltf"] + ["twist_%03d.obj" % a for a in (0, 15, 50, 85, 100)])
    ex = [("m0", {}, 0),
          ("m1", {"forearm": {"euler": [20, 15, 10]}, "upperarm": {"euler": [10, 0, 5]}}, 15),
          ("m2", {"forearm": {"euler": [-20, 50, 30]}, "upperarm": {"euler": [-10, 0, 20]}}, 50),
          ("m3", {"forearm": {"euler": [35, 85, -15]}, "upperarm": {"euler": [25, 0, -10]}}, 85),
          ("m4", {"forearm": {"euler": [-5, 100, 45]}, "upperarm": {"euler": [5, 0, 30]}}, 100),
          ("m5", {"forearm": {"euler": [10, -20, -30]}, "upperarm": {"euler": [-20, 0, -25]}}, 15)]
    hold = [("h0", {"forearm": {"rotation": quat_deg(10, 55, 5), "translation": [0, 1.02, 0]},
                    "upperarm": {"euler": [15, 0, 0]}}, 50)]
    entry = lambda n, p, a: {"name": n, "pose": p, "mesh": "twist_%03d.obj" % a}  # noqa: E731
    m = {"format": "skinffd-examples", "version": 1, "rest": "rest.gltf", "angle_unit": "degree",
         "rotation_order": "XYZ", "examples": [entry(*e) for e in ex], "holdout": [entry(*h) for h in hold]}
    path = os.path.join(folder, "examples.json")
    with open(path, "w") as f:
        json.dump(m, f, indent=1)
    return path


def write_half_lattice_rig(src, dst):
    """Copy a fitted rig with its first lattice shrunk along t to bind-space
    y in [0.5, 1.5]: half the arm lies outside it and two vertex rings lie
    exactly on its faces (t = 0 and t = 1 exactly in float32), probing "a
    point outside a lattice is not moved" and the boundary case the spec
    leaves open. Checksums are recomputed as the spec defines them, so the
    runtime must accept the file written by this independent writer."""
    with open(src, "rb") as f:
        data = bytearray(f.read())
    rig = S.parse(bytes(data))
    index = [i for i, sec in enumerate(rig.sections) if sec.tag == "FFDL"][0]
    sec = rig.sections[index]
    # The lattice records are FFDL's first array, right after its count
    # header; frame row 1 (the y row of the row-major 3x4) is at byte 16.
    struct.pack_into("<4f", data, sec.offset + 64 + 16, 0.0, 1.0, 0.0, 0.5)
    entry = 64 + 32 * index
    struct.pack_into("<I", data, entry + 24, zlib.crc32(bytes(data[sec.offset:sec.offset + sec.size])))
    count = struct.unpack_from("<I", data, 24)[0]
    struct.pack_into("<I", data, 28, zlib.crc32(bytes(data[64:64 + 32 * count])))
    struct.pack_into("<I", data, 60, zlib.crc32(bytes(data[:60])))
    with open(dst, "wb") as f:
        f.write(data)


# ---------------------------------------------------------------------------

def main(argv):
    if len(argv) != 3:
        print(__doc__.split("\n\n")[0])
        return 2
    binary, workdir = os.path.abspath(argv[1]), os.path.abspath(argv[2])
    os.makedirs(workdir, exist_ok=True)
    rep = Report()
    summary = []
    probe_poses = write_pose_probe(workdir)

    jobs = [(label, MANIFEST, opts, [("twist-arm", MANIFEST), ("probe poses", probe_poses)])
            for label, opts in RIGS]
    multi = write_multi_driver_set(workdir)
    jobs.append(("multi_swingtwist", multi, ["--driver-coordinates", "swing-twist"], [("probe multi", multi)]))

    for label, fit_manifest, opts, evals in jobs:
        rig_path = os.path.join(workdir, label + ".rig")
        print("\n== %s: skinffd fit %s %s" % (label, os.path.relpath(fit_manifest, "/"), " ".join(opts)))
        try:
            run([binary, "fit", fit_manifest, "-o", rig_path] + opts)
            rig = S.parse_file(rig_path)
        except (RuntimeError, S.RigError) as err:
            rep.check(False, "%s: fit and parse: %s" % (label, err))
            continue
        rep.check(True, "%s parsed by spec_rig (every validation rule it implements)" % label)
        check_structure(rep, rig_path, rig)
        check_against_gltf(rep, rig, os.path.join(os.path.dirname(fit_manifest), "rest.gltf"))
        for set_label, mpath in evals:
            out_dir = os.path.join(workdir, "eval_%s_%s" % (label, set_label.replace(" ", "_")))
            try:
                worst, angle = compare_eval(rep, binary, rig_path, rig, mpath, out_dir, label)
            except (RuntimeError, S.RigError) as err:
                rep.check(False, "%s: eval on %s: %s" % (label, set_label, err))
                continue
            summary.append((label, set_label, worst, angle))

    # Crafted rigs: the fitted FFD rigs with a lattice covering half the arm.
    for label in ("arm", "arm_linear"):
        src = os.path.join(workdir, label + ".rig")
        dst = os.path.join(workdir, label + "_half_lattice.rig")
        print("\n== %s_half_lattice: %s.rig with its lattice shrunk to y in [0.5, 1.5]" % (label, label))
        try:
            write_half_lattice_rig(src, dst)
            rig = S.parse_file(dst)
            outside = sum(1 for p in rig.positions if not S.inside(S.lattice_coords(rig.lattices[0], p)))
            on_face = sum(1 for p in rig.positions if S.lattice_coords(rig.lattices[0], p)[1] in (0.0, 1.0))
            rep.info("%d vertices outside the lattice, %d exactly on its t faces" % (outside, on_face))
            out_dir = os.path.join(workdir, "eval_%s_half_lattice" % label)
            worst, angle = compare_eval(rep, binary, dst, rig, MANIFEST, out_dir, label + "_half")
            summary.append((label + "_half", "twist-arm", worst, angle))
        except (OSError, IndexError, RuntimeError, S.RigError) as err:
            rep.check(False, "%s_half_lattice: %s" % (label, err))

    print("\n== largest |x_spec - x_eval| relative to the rest bounding-box diagonal (tolerance %.0e),"
          " largest angle between normals (tolerance %.0e rad)" % (TOLERANCE, NORMAL_TOLERANCE))
    for label, set_label, worst, angle in summary:
        ok = worst <= TOLERANCE and angle <= NORMAL_TOLERANCE
        print("  %-18s %-12s %.3e  %.3e rad  %s" % (label, set_label, worst, angle, "ok" if ok else "FAIL"))
    if rep.failures:
        print("\n%d check(s) failed:" % len(rep.failures))
        for f in rep.failures:
            print("  " + f)
        return 1
    print("\nall checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
