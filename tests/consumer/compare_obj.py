# SPDX-License-Identifier: MIT
"""compare_obj.py REFERENCE.obj CANDIDATE.obj TOLERANCE

Fails unless both OBJs hold the same number of vertices and every vertex of
CANDIDATE lies within TOLERANCE x REFERENCE's bounding-box diagonal of its
counterpart (Euclidean distance)."""
import math
import sys


def vertices(path):
    with open(path) as f:
        return [tuple(map(float, line.split()[1:4])) for line in f if line.startswith("v ")]


reference, candidate = vertices(sys.argv[1]), vertices(sys.argv[2])
tolerance = float(sys.argv[3])
if len(reference) != len(candidate) or not reference:
    sys.exit(f"{sys.argv[2]}: {len(candidate)} vertices, {sys.argv[1]} has {len(reference)}")
lo = [min(v[c] for v in reference) for c in range(3)]
hi = [max(v[c] for v in reference) for c in range(3)]
diagonal = math.dist(lo, hi)
worst = max(math.dist(a, b) for a, b in zip(reference, candidate))
if worst > tolerance * diagonal:
    sys.exit(f"{sys.argv[2]}: a vertex is {worst / diagonal:.3g} of the diagonal from {sys.argv[1]}'s")
