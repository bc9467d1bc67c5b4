#!/usr/bin/env python3
# SPDX-License-Identifier: MIT
"""Generates the project's own example sets for bending and twisting arms.

    python3 tests/data/generate_arm_sets.py

writes tests/data/bend-arm, tests/data/twist-bend-arm, tests/data/twist-wide-arm,
tests/data/flex-bulge-arm and tests/data/twist-arm-4k.

All sets share one rest model: a cylinder along +Y (radius 0.25, length 2,
33 rings of 24 vertices = 792 vertices), joints upperarm (y = 0) -> forearm
(the elbow, y = 1) -> hand (y = 2), rigid initial weights (upperarm below the
elbow, forearm above), like ../shared/data/twist-arm. The exception is
twist-arm-4k, whose rest model is the same arm at a finer resolution
(rest_mesh(100, 40): 100 rings of 40 vertices = 4,000 vertices).

The example shapes are sculpted analytically, not skinned, so that weights
alone cannot reproduce them:
- the elbow flex (forearm Euler Z, the bend) is spread over y in [0.8, 1.2]
  around the elbow instead of a hinge;
- a twist (forearm Euler Y) is spread along the forearm, from none at the
  elbow to all of it at the wrist;
- a biceps-like bulge on the inner side of the bend grows with the square of
  the flex angle (so its profile is not linear in the angle), up to 0.06 at
  120 degrees, centred at y = 0.55.

bend-arm: flex 0, 30, 60, 90, 120 degrees; holdout 15, 45, 75, 105.
twist-bend-arm: twist {0, 45, 90} x flex {0, 60, 120}; holdout four poses in
between.

twist-wide-arm (sculpt_twist_wide): forearm twist (Euler Y) only, over
negative and beyond-100-degree angles: examples -60, -25, 0, 35, 70, 110, 150
degrees; holdout -45, -12, 18, 52, 90, 130. The twist is spread along the
forearm as above. Near the elbow (centred at y = 1.12, on the forearm side)
the flesh changes its radius, non-linearly and asymmetrically in the angle:
a positive twist swells it by 0.05 * (1 - cos t) / 2 (quadratic for small t,
0.047 at 150 degrees), weighted towards +Z; a negative twist thins it by
0.04 * sin^2 t (0.03 at -60 degrees), weighted towards -Z. So the correction
is V-shaped around 0 and curved on each side: a table of corrections can
follow it, a correction linear in the angle cannot.

flex-bulge-arm (sculpt_flex_bulge): elbow flex (Euler Z) only, from slight
hyperextension to deep flex: examples -20, 0, 25, 50, 80, 110, 140 degrees;
holdout -10, 12, 38, 65, 95, 125. The flex is spread around the elbow as
above. Sculpted on top of it:
- a biceps-like bulge on the inner side (-X) centred at y = 0.55 that swells
  with a saturating profile, 0.07 * smoothstep(flex / 110) (zero for negative
  flex, full from 110 degrees on);
- a volume-preserving thickening all round the elbow (y = 1.0), by
  0.03 * (1 - cos flex) / 2;
- a crease on the folding side of the elbow, pulled in by
  0.035 * smoothstep(flex / 140) on the inner side (-X) when flexing and by
  0.015 * smoothstep(-flex / 40) on the outer side (+X) when hyperextended.

twist-arm-4k: twist-wide-arm (same sculpt_twist_wide, same example and holdout
angles) on the 4,000-vertex rest model, for sizes nearer a real character.

Example files are named t<twist>_b<flex>, with an "m" before negative angles
(tm060_b000 is twist -60). Standard library only; deterministic output.
"""
import base64
import json
import math
import os
import struct

RINGS, SEGMENTS, RADIUS, LENGTH = 33, 24, 0.25, 2.0
ELBOW = 1.0


def rest_mesh(rings=RINGS, segments=SEGMENTS):
    """The rest cylinder: `rings` rings (y = 0 to LENGTH) of `segments` vertices each."""
    positions, normals, triangles = [], [], []
    for r in range(rings):
        y = LENGTH * r / (rings - 1)
        for s in range(segments):
            phi = 2 * math.pi * s / segments
            positions.append((RADIUS * math.cos(phi), y, RADIUS * math.sin(phi)))
            normals.append((math.cos(phi), 0.0, math.sin(phi)))
    for r in range(rings - 1):
        for s in range(segments):
            a = r * segments + s
            b = r * segments + (s + 1) % segments
            c, d = a + segments, b + segments
            triangles += [a, c, b, b, c, d]
    assert len(positions) <= 65536  # indices are written as unsigned shorts
    return positions, normals, triangles


def smoothstep(x):
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


def rot_y(a, p):
    c, s = math.cos(a), math.sin(a)
    return (c * p[0] + s * p[2], p[1], -s * p[0] + c * p[2])


def rot_z(a, p):
    c, s = math.cos(a), math.sin(a)
    return (c * p[0] - s * p[1], s * p[0] + c * p[1], p[2])


def sculpt(p, twist_deg, bend_deg):
    """The target position of rest vertex p for forearm Euler (0, twist, bend)."""
    x, y, z = p
    # Biceps bulge: inner side of the bend (-X, where the forearm folds to).
    flex = bend_deg / 120.0
    r = math.hypot(x, z)
    inner = max(0.0, -x / r) if r > 0 else 0.0
    bulge = 0.06 * flex * flex * math.exp(-((y - 0.55) / 0.18) ** 2) * inner * inner
    if r > 0:
        x, z = x * (1 + bulge / r), z * (1 + bulge / r)
    # Twist spread along the forearm, bend spread around the elbow; both about
    # the elbow, twist first (the pose's Rz(bend) * Ry(twist)).
    local = (x, y - ELBOW, z)
    local = rot_y(math.radians(twist_deg) * min(max((y - ELBOW) / (LENGTH - ELBOW), 0.0), 1.0), local)
    local = rot_z(math.radians(bend_deg) * smoothstep((y - (ELBOW - 0.2)) / 0.4), local)
    return (local[0], local[1] + ELBOW, local[2])


def _ramp_twist_bend(p, twist_deg, bend_deg):
    """Twist spread along the forearm, then flex spread around the elbow (as in sculpt)."""
    x, y, z = p
    local = (x, y - ELBOW, z)
    local = rot_y(math.radians(twist_deg) * min(max((y - ELBOW) / (LENGTH - ELBOW), 0.0), 1.0), local)
    local = rot_z(math.radians(bend_deg) * smoothstep((y - (ELBOW - 0.2)) / 0.4), local)
    return (local[0], local[1] + ELBOW, local[2])


def _scale_radius(p, dr):
    """Moves p away from the Y axis by dr (inwards for dr < 0)."""
    x, y, z = p
    r = math.hypot(x, z)
    if r == 0:
        return p
    return (x * (1 + dr / r), y, z * (1 + dr / r))


def sculpt_twist_wide(p, twist_deg, bend_deg):
    """twist-wide-arm: twist spread along the forearm plus an elbow radius
    change that is V-shaped/curved and asymmetric in the twist angle."""
    x, y, z = p
    t = math.radians(twist_deg)
    r = math.hypot(x, z)
    side = z / r if r > 0 else 0.0  # +1 on the +Z side, -1 on the -Z side
    near_elbow = math.exp(-((y - 1.12) / 0.15) ** 2)
    if t >= 0:
        dr = 0.05 * (1 - math.cos(t)) / 2 * (0.7 + 0.3 * side)
    else:
        dr = -0.04 * math.sin(t) ** 2 * (0.7 - 0.3 * side)
    p = _scale_radius(p, dr * near_elbow)
    return _ramp_twist_bend(p, twist_deg, bend_deg)


def sculpt_flex_bulge(p, twist_deg, bend_deg):
    """flex-bulge-arm: flex spread around the elbow plus a saturating biceps
    bulge, a volume-preserving elbow thickening and a crease on the folding side."""
    x, y, z = p
    r = math.hypot(x, z)
    inner = max(0.0, -x / r) if r > 0 else 0.0
    outer = max(0.0, x / r) if r > 0 else 0.0
    biceps = 0.07 * smoothstep(bend_deg / 110.0) * math.exp(-((y - 0.55) / 0.18) ** 2) * inner * inner
    thick = 0.03 * (1 - math.cos(math.radians(bend_deg))) / 2 * math.exp(-((y - ELBOW) / 0.15) ** 2)
    band = math.exp(-((y - ELBOW) / 0.07) ** 2)
    crease = (0.035 * smoothstep(bend_deg / 140.0) * inner ** 3
              + 0.015 * smoothstep(-bend_deg / 40.0) * outer ** 3) * band
    p = _scale_radius(p, biceps + thick - crease)
    return _ramp_twist_bend(p, twist_deg, bend_deg)


def write_gltf(path, positions, normals, triangles):
    joints, weights = [], []
    for p in positions:
        joints.append((0, 0, 0, 0) if p[1] < ELBOW else (1, 0, 0, 0))
        weights.append((1.0, 0.0, 0.0, 0.0))
    # Inverse bind matrices (column-major): translations by minus each joint's rest origin.
    ibms = [[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, -y, 0, 1] for y in (0.0, 1.0, 2.0)]
    chunks = [
        b"".join(struct.pack("<3f", *p) for p in positions),
        b"".join(struct.pack("<3f", *n) for n in normals),
        b"".join(struct.pack("<4H", *j) for j in joints),
        b"".join(struct.pack("<4f", *w) for w in weights),
        b"".join(struct.pack("<H", i) for i in triangles),
        b"".join(struct.pack("<16f", *m) for m in ibms),
    ]
    views, offset, data = [], 0, b""
    for chunk in chunks:
        while len(data) % 4:
            data += b"\0"
        views.append({"buffer": 0, "byteOffset": len(data), "byteLength": len(chunk)})
        data += chunk
    V = len(positions)
    lo = [min(p[c] for p in positions) for c in range(3)]
    hi = [max(p[c] for p in positions) for c in range(3)]
    gltf = {
        "asset": {"version": "2.0", "generator": "skinffd tests/data/generate_arm_sets.py"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [
            {"name": "arm", "mesh": 0, "skin": 0},
            {"name": "upperarm", "translation": [0.0, 0.0, 0.0], "children": [2]},
            {"name": "forearm", "translation": [0.0, 1.0, 0.0], "children": [3]},
            {"name": "hand", "translation": [0.0, 1.0, 0.0]},
        ],
        "meshes": [{"name": "arm", "primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "JOINTS_0": 2,
                                                                   "WEIGHTS_0": 3}, "indices": 4, "mode": 4}]}],
        "skins": [{"name": "arm_skin", "inverseBindMatrices": 5, "joints": [1, 2, 3], "skeleton": 1}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": V, "type": "VEC3", "min": lo, "max": hi},
            {"bufferView": 1, "componentType": 5126, "count": V, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": V, "type": "VEC4"},
            {"bufferView": 3, "componentType": 5126, "count": V, "type": "VEC4"},
            {"bufferView": 4, "componentType": 5123, "count": len(triangles), "type": "SCALAR"},
            {"bufferView": 5, "componentType": 5126, "count": 3, "type": "MAT4"},
        ],
        "bufferViews": views,
        "buffers": [{"byteLength": len(data),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode()}],
    }
    with open(path, "w") as f:
        json.dump(gltf, f, indent=1)
        f.write("\n")


def _angle_name(a):
    return ("m%03d" % -a) if a < 0 else ("%03d" % a)


def write_set(folder, examples, holdout, positions, normals, triangles, shape=sculpt):
    os.makedirs(folder, exist_ok=True)
    write_gltf(os.path.join(folder, "rest.gltf"), positions, normals, triangles)

    def entries(poses):
        out = []
        for twist, bend in poses:
            name = "t%s_b%s" % (_angle_name(twist), _angle_name(bend))
            with open(os.path.join(folder, name + ".obj"), "w") as f:
                f.write("# skinffd generated: twist %g, bend %g degrees\n" % (twist, bend))
                for p in positions:
                    f.write("v %.7f %.7f %.7f\n" % shape(p, twist, bend))
            out.append({"name": name, "pose": {"forearm": {"euler": [0.0, float(twist), float(bend)]}},
                        "mesh": name + ".obj"})
        return out

    manifest = {"format": "skinffd-examples", "version": 1, "rest": "rest.gltf", "angle_unit": "degree",
                "rotation_order": "XYZ", "examples": entries(examples), "holdout": entries(holdout)}
    with open(os.path.join(folder, "examples.json"), "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")


TWIST_WIDE_EXAMPLES = [(t, 0) for t in (-60, -25, 0, 35, 70, 110, 150)]
TWIST_WIDE_HOLDOUT = [(t, 0) for t in (-45, -12, 18, 52, 90, 130)]


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    positions, normals, triangles = rest_mesh()
    write_set(os.path.join(here, "bend-arm"), [(0, b) for b in (0, 30, 60, 90, 120)],
              [(0, b) for b in (15, 45, 75, 105)], positions, normals, triangles)
    write_set(os.path.join(here, "twist-bend-arm"), [(t, b) for t in (0, 45, 90) for b in (0, 60, 120)],
              [(22, 30), (67, 90), (30, 100), (80, 20)], positions, normals, triangles)
    write_set(os.path.join(here, "twist-wide-arm"), TWIST_WIDE_EXAMPLES, TWIST_WIDE_HOLDOUT,
              positions, normals, triangles, shape=sculpt_twist_wide)
    write_set(os.path.join(here, "flex-bulge-arm"), [(0, b) for b in (-20, 0, 25, 50, 80, 110, 140)],
              [(0, b) for b in (-10, 12, 38, 65, 95, 125)], positions, normals, triangles,
              shape=sculpt_flex_bulge)
    positions_4k, normals_4k, triangles_4k = rest_mesh(100, 40)
    write_set(os.path.join(here, "twist-arm-4k"), TWIST_WIDE_EXAMPLES, TWIST_WIDE_HOLDOUT,
              positions_4k, normals_4k, triangles_4k, shape=sculpt_twist_wide)


if __name__ == "__main__":
    main()
