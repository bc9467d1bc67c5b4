"""An independent reader and evaluator of skinffd rig files (version 1.0).

Written from docs/rig-file.md alone (plus the example-set manifest described
in ../shared/data/README.md and the glTF 2.0 conventions it cites), without
reading the C++ reader or runtime: if this module and the runtime agree, the
spec is sufficient to consume a rig file.  Python 3 standard library only.

Everything is computed in double precision; the runtime uses float32, so the
two agree to rounding, not bit for bit.

Where the spec leaves a choice open, the choice made here is marked
"SPEC GAP" with the section it concerns; check_rig.py reports which choices
the runtime turned out to share.
"""

import json
import math
import struct
import zlib

MAGIC = b"SKFDRIG\x1a"
HEADER_SIZE = 64
ENTRY_SIZE = 32
ALIGN = 64
MAX_SECTIONS = 64
KNOWN_TAGS = ("SKEL", "GEOM", "TANG", "WGHT", "FFDL", "NAME", "TRIS", "RPRT")
REQUIRED_TAGS = ("SKEL", "GEOM", "WGHT")

# Enumerations of the spec (FFDL section).
BASIS_BERNSTEIN, BASIS_BSPLINE = 0, 1
MODEL_LINEAR, MODEL_TABLE = 0, 1
COORD_EULER, COORD_TWIST, COORD_SWING_A, COORD_SWING_B = 0, 1, 2, 3

# "Validation on load" bounds.
MAX_MAGNITUDE = 1e8
MAX_SCALE = 1e3
MAX_CHAIN_STRETCH = 1e6
# SPEC GAP (Validation on load): "unit rest rotations" and "invertible lattice
# frames" are checked but no tolerance is given; these are this reader's.
UNIT_QUAT_TOL = 1e-4
MIN_FRAME_DET_REL = 1e-12


class RigError(ValueError):
    """The file violates docs/rig-file.md (the runtime must refuse it)."""


def crc32(data):
    # zlib's crc32 is exactly the checksum the spec names.
    return zlib.crc32(data) & 0xFFFFFFFF


def align_up(n):
    return (n + ALIGN - 1) // ALIGN * ALIGN


# ---------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------

class Section:
    """One section table entry and the bytes it points at."""

    def __init__(self, tag, flags, offset, size, crc, data):
        self.tag, self.flags, self.offset, self.size, self.crc = tag, flags, offset, size, crc
        self.data = data

    @property
    def required(self):
        return bool(self.flags & 1)


class Rig:
    """A decoded rig file; arrays are flat Python lists as stored."""

    def __init__(self):
        self.version = (0, 0)
        self.file_size = 0
        self.sections = []          # Section objects in table order
        self.unknown_sections = []  # tags skipped (optional, unknown)
        # SKEL
        self.joint_count = 0
        self.parents = []
        self.rest_t = []            # [(x, y, z)] per joint
        self.rest_q = []            # [(x, y, z, w)] per joint
        self.rest_s = []
        self.parent_offsets = []    # 4x4 per joint (bottom row 0 0 0 1)
        self.inverse_binds = []     # 4x4 per joint
        # GEOM / TANG
        self.vertex_count = 0
        self.positions = []         # [(x, y, z)]
        self.normals = None         # [(x, y, z)] or None
        self.tangents = None        # [(x, y, z, w)] or None
        # WGHT
        self.influences = 0
        self.index_encoding = 0
        self.joint_indices = []     # flat V*K
        self.weights_raw = []       # flat V*K, u16
        # FFDL
        self.lattices = []          # dicts
        self.drivers = []           # dicts
        self.coefficients = []
        self.keys = []
        # NAME / TRIS / RPRT
        self.skin_indices = None
        self.names = None
        self.triangles = None
        self.report_text = None

    # Convenience views ----------------------------------------------------
    def weights(self, v):
        """Dequantised (joint, weight) slots of vertex v, unused slots dropped."""
        k = self.influences
        out = []
        for s in range(v * k, v * k + k):
            w = self.weights_raw[s]
            if w:
                out.append((self.joint_indices[s], w / 65535.0))
        return out

    def joint_by_name(self, name):
        """Rig joint index for a manifest joint name ("#k" = skin entry k)."""
        # SPEC GAP (NAME): the manifest names joints by glTF node name or by
        # skin index; only the optional NAME section links rig joints to
        # either. Without it this reader assumes rig order == skin order.
        if name.startswith("#"):
            k = int(name[1:])
            if self.skin_indices is None:
                return k
            return self.skin_indices.index(k)
        if self.names is None:
            raise RigError("pose names joint %r but the rig has no NAME section" % name)
        return self.names.index(name)


def _u32s(buf, off, n):
    return list(struct.unpack_from("<%dI" % n, buf, off)) if n else []


def _f32s(buf, off, n):
    return list(struct.unpack_from("<%df" % n, buf, off)) if n else []


def _mat34(vals):
    """Row-major 3x4 (12 floats) -> 4x4 nested list with bottom row 0 0 0 1."""
    return [list(vals[0:4]), list(vals[4:8]), list(vals[8:12]), [0.0, 0.0, 0.0, 1.0]]


class _SectionReader:
    """Walks a section's layout: a 64-byte count header, then arrays, each at
    the next 64-byte boundary of the section; checks all else is zero."""

    def __init__(self, sec, n_counts):
        self.sec = sec
        self.buf = sec.data
        if len(self.buf) < HEADER_SIZE:
            raise RigError("%s: shorter than its 64-byte count header" % sec.tag)
        self.counts = _u32s(self.buf, 0, n_counts)
        # Words of the count header beyond the listed counts must be zero.
        for i in range(n_counts, 16):
            if struct.unpack_from("<I", self.buf, 4 * i)[0] != 0:
                raise RigError("%s: count header word %d is not zero" % (sec.tag, i))
        self.pos = HEADER_SIZE   # end of the previous array
        self.spans = []          # (start, end) of every array, for the zero check

    def array(self, nbytes):
        """Section offset of the next array of nbytes bytes."""
        # "An empty array takes no room": it does not move the position.
        if nbytes == 0:
            return self.pos
        start = align_up(self.pos)
        end = start + nbytes
        if end > len(self.buf):
            raise RigError("%s: arrays need %d bytes, section has %d" % (self.sec.tag, end, len(self.buf)))
        self.spans.append((start, end))
        self.pos = end
        return start

    def finish(self):
        size = len(self.buf)
        # A section's size is its arrays' end, or that end rounded up to a
        # multiple of 64 (docs/rig-file.md, Sections).
        if size not in (self.pos, align_up(self.pos)):
            raise RigError("%s: size %d, arrays end at %d" % (self.sec.tag, size, self.pos))
        # Every byte outside the arrays (after the count header) is zero.
        cursor = HEADER_SIZE
        for start, end in self.spans + [(size, size)]:
            if any(self.buf[cursor:start]):
                raise RigError("%s: non-zero padding at %d..%d" % (self.sec.tag, cursor, start))
            cursor = end


def parse(data, check_bounds=True):
    """Decode and validate a rig file's bytes; raises RigError on violation."""
    rig = Rig()
    if len(data) < HEADER_SIZE:
        raise RigError("file shorter than the header")
    if data[0:8] != MAGIC:
        raise RigError("bad magic")
    major, minor, header_size, file_size, s_count, table_crc = struct.unpack_from("<HHIQII", data, 8)
    header_crc = struct.unpack_from("<I", data, 60)[0]
    if header_size != HEADER_SIZE:
        raise RigError("header size %d" % header_size)
    if crc32(data[0:60]) != header_crc:
        raise RigError("header checksum mismatch")
    if major != 1:
        raise RigError("version major %d" % major)
    if file_size != len(data):
        raise RigError("file size field %d, file has %d bytes" % (file_size, len(data)))
    if any(data[32:60]):
        raise RigError("reserved header bytes 32..59 not zero")
    if s_count > MAX_SECTIONS:
        raise RigError("section count %d" % s_count)
    table_end = HEADER_SIZE + ENTRY_SIZE * s_count
    if table_end > len(data):
        raise RigError("section table beyond the file")
    if crc32(data[HEADER_SIZE:table_end]) != table_crc:
        raise RigError("section table checksum mismatch")
    rig.version = (major, minor)
    rig.file_size = file_size

    by_tag = {}
    for i in range(s_count):
        e = HEADER_SIZE + ENTRY_SIZE * i
        tag_bytes = data[e:e + 4]
        flags, offset, size, crc, reserved = struct.unpack_from("<IQQII", data, e + 4)
        try:
            tag = tag_bytes.decode("ascii")
        except UnicodeDecodeError:
            raise RigError("section %d: tag not ASCII" % i)
        if flags & ~1:
            raise RigError("%s: reserved flag bits set" % tag)
        if reserved:
            raise RigError("%s: reserved entry word not zero" % tag)
        if offset % ALIGN or offset < table_end:
            raise RigError("%s: offset %d not aligned or inside the table" % (tag, offset))
        if offset + size > len(data):
            raise RigError("%s: beyond the end of the file" % tag)
        body = data[offset:offset + size]
        if crc32(body) != crc:
            raise RigError("%s: checksum mismatch" % tag)
        sec = Section(tag, flags, offset, size, crc, body)
        rig.sections.append(sec)
        if tag in KNOWN_TAGS:
            if tag in by_tag:
                raise RigError("%s appears twice" % tag)
            by_tag[tag] = sec
        elif sec.required:
            raise RigError("unknown required section %s" % tag)
        else:
            rig.unknown_sections.append(tag)
    # SPEC GAP (Section table): nothing says whether sections may overlap
    # each other or must appear in file order; this reader allows both.
    for tag in REQUIRED_TAGS:
        if tag not in by_tag:
            raise RigError("required section %s missing" % tag)

    _read_skel(rig, by_tag["SKEL"])
    _read_geom(rig, by_tag["GEOM"])
    if "TANG" in by_tag:
        _read_tang(rig, by_tag["TANG"])
    _read_wght(rig, by_tag["WGHT"])
    if "FFDL" in by_tag:
        _read_ffdl(rig, by_tag["FFDL"])
    if "NAME" in by_tag:
        _read_name(rig, by_tag["NAME"])
    if "TRIS" in by_tag:
        _read_tris(rig, by_tag["TRIS"])
    if "RPRT" in by_tag:
        _read_rprt(rig, by_tag["RPRT"])
    if check_bounds:
        _check_bounds(rig)
    return rig


def parse_file(path, check_bounds=True):
    with open(path, "rb") as f:
        return parse(f.read(), check_bounds)


def _read_skel(rig, sec):
    r = _SectionReader(sec, 2)
    j, order = r.counts
    if not 1 <= j <= 65535:
        raise RigError("SKEL: joint count %d" % j)
    if order != 0:
        raise RigError("SKEL: rotation order %d" % order)
    buf = sec.data
    parents = list(struct.unpack_from("<%di" % j, buf, r.array(4 * j)))
    t = _f32s(buf, r.array(12 * j), 3 * j)
    q = _f32s(buf, r.array(16 * j), 4 * j)
    s = _f32s(buf, r.array(12 * j), 3 * j)
    po = _f32s(buf, r.array(48 * j), 12 * j)
    ibm = _f32s(buf, r.array(48 * j), 12 * j)
    r.finish()
    for i, p in enumerate(parents):
        # Parents first: a parent index is below its own index, or -1.
        if not (p == -1 or 0 <= p < i):
            raise RigError("SKEL: joint %d has parent %d" % (i, p))
    rig.joint_count = j
    rig.parents = parents
    rig.rest_t = [tuple(t[3 * i:3 * i + 3]) for i in range(j)]
    rig.rest_q = [tuple(q[4 * i:4 * i + 4]) for i in range(j)]
    rig.rest_s = [tuple(s[3 * i:3 * i + 3]) for i in range(j)]
    rig.parent_offsets = [_mat34(po[12 * i:12 * i + 12]) for i in range(j)]
    rig.inverse_binds = [_mat34(ibm[12 * i:12 * i + 12]) for i in range(j)]
    for i, qq in enumerate(rig.rest_q):
        if abs(math.sqrt(sum(c * c for c in qq)) - 1.0) > UNIT_QUAT_TOL:
            raise RigError("SKEL: rest rotation of joint %d is not unit" % i)


def _read_geom(rig, sec):
    r = _SectionReader(sec, 2)
    v, has_n = r.counts
    if not 1 <= v <= 1 << 26:
        raise RigError("GEOM: vertex count %d" % v)
    if has_n not in (0, 1):
        raise RigError("GEOM: has-normals flag %d" % has_n)
    buf = sec.data
    p = _f32s(buf, r.array(12 * v), 3 * v)
    n = _f32s(buf, r.array(12 * v), 3 * v) if has_n else None
    r.finish()
    rig.vertex_count = v
    rig.positions = [tuple(p[3 * i:3 * i + 3]) for i in range(v)]
    rig.normals = [tuple(n[3 * i:3 * i + 3]) for i in range(v)] if n is not None else None


def _read_tang(rig, sec):
    r = _SectionReader(sec, 1)
    (v,) = r.counts
    if v != rig.vertex_count:
        raise RigError("TANG: vertex count %d, GEOM has %d" % (v, rig.vertex_count))
    if rig.normals is None:
        raise RigError("TANG without GEOM normals")
    t = _f32s(sec.data, r.array(16 * v), 4 * v)
    r.finish()
    rig.tangents = [tuple(t[4 * i:4 * i + 4]) for i in range(v)]
    for i, tt in enumerate(rig.tangents):
        if tt[3] not in (1.0, -1.0):
            raise RigError("TANG: handedness of vertex %d is %r" % (i, tt[3]))


def _read_wght(rig, sec):
    r = _SectionReader(sec, 4)
    v, k, wenc, ienc = r.counts
    if v != rig.vertex_count:
        raise RigError("WGHT: vertex count %d, GEOM has %d" % (v, rig.vertex_count))
    if not 1 <= k <= 8:
        raise RigError("WGHT: influences %d" % k)
    if wenc != 1:
        raise RigError("WGHT: weight encoding %d" % wenc)
    if ienc not in (1, 2):
        raise RigError("WGHT: index encoding %d" % ienc)
    buf = sec.data
    n = v * k
    if ienc == 1:
        idx = list(buf[r.array(n):][:n])
    else:
        idx = list(struct.unpack_from("<%dH" % n, buf, r.array(2 * n)))
    w = list(struct.unpack_from("<%dH" % n, buf, r.array(2 * n)))
    r.finish()
    jc = rig.joint_count
    for vi in range(v):
        if sum(w[vi * k:vi * k + k]) != 65535:
            raise RigError("WGHT: weights of vertex %d do not sum to 65535" % vi)
    # Every slot's index is range-checked, used or not.
    for s, ji in enumerate(idx):
        if ji >= jc:
            raise RigError("WGHT: slot %d names joint %d of %d" % (s, ji, jc))
    rig.influences, rig.index_encoding = k, ienc
    rig.joint_indices, rig.weights_raw = idx, w


def control_counts(lat):
    """Control points along s, t, u for a lattice record."""
    extra = 1 if lat["basis"] == BASIS_BERNSTEIN else 3
    return tuple(d + extra for d in lat["divisions"])


def _read_ffdl(rig, sec):
    r = _SectionReader(sec, 4)
    L, D, C, N = r.counts
    if L > 256:
        raise RigError("FFDL: %d lattices" % L)
    if D > 1024:
        raise RigError("FFDL: %d drivers" % D)
    buf = sec.data
    lat_off = r.array(64 * L)
    drv_off = r.array(32 * D)
    coef = _f32s(buf, r.array(4 * C), C)
    keys = _f32s(buf, r.array(4 * N), N)
    r.finish()
    lattices = []
    for i in range(L):
        o = lat_off + 64 * i
        frame = _f32s(buf, o, 12)
        divs = _u32s(buf, o + 48, 3)
        basis = struct.unpack_from("<I", buf, o + 60)[0]
        if any(not 1 <= d <= 16 for d in divs):
            raise RigError("FFDL: lattice %d divisions %r" % (i, divs))
        if basis not in (BASIS_BERNSTEIN, BASIS_BSPLINE):
            raise RigError("FFDL: lattice %d basis %d" % (i, basis))
        m = _mat34(frame)
        det = _det3(m)
        scale = max(abs(x) for row in m[:3] for x in row[:3]) or 1.0
        if not abs(det) > MIN_FRAME_DET_REL * scale ** 3:
            raise RigError("FFDL: lattice %d frame not invertible" % i)
        lattices.append({"frame": m, "frame_inv": _inv_affine(m), "divisions": tuple(divs), "basis": basis})
    drivers = []
    expected_off = 0
    for i in range(D):
        o = drv_off + 32 * i
        joint, axis, lat, model, c_off, k_off, k_cnt, coord = _u32s(buf, o, 8)
        if joint >= rig.joint_count or axis > 2 or lat >= L:
            raise RigError("FFDL: driver %d joint/axis/lattice out of range" % i)
        if model not in (MODEL_LINEAR, MODEL_TABLE):
            raise RigError("FFDL: driver %d model %d" % (i, model))
        if coord > 3:
            raise RigError("FFDL: driver %d coordinate %d" % (i, coord))
        if model == MODEL_LINEAR:
            # A linear driver's key offset is not read (FFDL).
            if k_cnt != 0:
                raise RigError("FFDL: linear driver %d has %d keys" % (i, k_cnt))
            n_basis = 1
        else:
            if not 2 <= k_cnt <= 64 or k_off + k_cnt > N:
                raise RigError("FFDL: table driver %d keys %d+%d of %d" % (i, k_off, k_cnt, N))
            kk = keys[k_off:k_off + k_cnt]
            if any(b <= a for a, b in zip(kk, kk[1:])):
                raise RigError("FFDL: driver %d keys not strictly increasing" % i)
            n_basis = k_cnt
        ps, pt, pu = control_counts(lattices[lat])
        n_coef = 3 * ps * pt * pu * n_basis
        # Coefficient ranges follow each other in driver order.
        if c_off != expected_off:
            raise RigError("FFDL: driver %d coefficient offset %d, expected %d" % (i, c_off, expected_off))
        expected_off += n_coef
        drivers.append({"joint": joint, "axis": axis, "lattice": lat, "model": model,
                        "coef_offset": c_off, "key_offset": k_off, "key_count": k_cnt,
                        "coordinate": coord, "n_basis": n_basis, "n_coef": n_coef})
    # ... and cover all C.
    if expected_off != C:
        raise RigError("FFDL: drivers cover %d of %d coefficients" % (expected_off, C))
    # SPEC GAP (FFDL): nothing says whether table keys must be covered by the
    # drivers' key ranges, or whether drivers may share keys. Not checked.
    rig.lattices, rig.drivers, rig.coefficients, rig.keys = lattices, drivers, coef, keys


def _read_name(rig, sec):
    r = _SectionReader(sec, 2)
    j, text_size = r.counts
    if j != rig.joint_count:
        raise RigError("NAME: %d joints, SKEL has %d" % (j, rig.joint_count))
    buf = sec.data
    skin = _u32s(buf, r.array(4 * j), j)
    offs = _u32s(buf, r.array(4 * (j + 1)), j + 1)
    t0 = r.array(text_size)
    text = bytes(buf[t0:t0 + text_size])
    r.finish()
    # SPEC GAP (NAME): offsets are "non-decreasing"; that the first is 0 and
    # the last equals the text size is assumed, not stated. Uniqueness of
    # skin indices (or names) is not stated either.
    if any(b < a for a, b in zip(offs, offs[1:])) or offs[-1] > text_size:
        raise RigError("NAME: name offsets out of order or beyond the text")
    rig.skin_indices = skin
    rig.names = [text[offs[i]:offs[i + 1]].decode("utf-8") for i in range(j)]


def _read_tris(rig, sec):
    r = _SectionReader(sec, 1)
    (t,) = r.counts
    if t > 1 << 27:
        raise RigError("TRIS: %d triangles" % t)
    idx = _u32s(sec.data, r.array(12 * t), 3 * t)
    r.finish()
    if any(i >= rig.vertex_count for i in idx):
        raise RigError("TRIS: vertex index out of range")
    rig.triangles = [tuple(idx[3 * i:3 * i + 3]) for i in range(t)]


def _read_rprt(rig, sec):
    r = _SectionReader(sec, 1)
    (n,) = r.counts
    o = r.array(n)
    text = bytes(sec.data[o:o + n])
    r.finish()
    rig.report_text = text.decode("utf-8")


def _spectral_bound(m):
    """sqrt of the largest row sum of |A^T A| for the linear part A (spec)."""
    a = [row[:3] for row in m[:3]]
    ata = [[sum(a[k][i] * a[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    return math.sqrt(max(sum(abs(x) for x in row) for row in ata))


def _check_bounds(rig):
    """The finiteness and magnitude bounds of "Validation on load"."""
    def finite_bounded(vals, what, limit=MAX_MAGNITUDE):
        for x in vals:
            if not math.isfinite(x) or abs(x) > limit:
                raise RigError("%s: value %r out of bounds" % (what, x))

    for j in range(rig.joint_count):
        finite_bounded(rig.rest_t[j], "rest translation")
        finite_bounded(rig.rest_q[j], "rest rotation")
        finite_bounded(rig.rest_s[j], "rest scale", MAX_SCALE)
        finite_bounded([x for row in rig.parent_offsets[j][:3] for x in row], "parent offset")
        finite_bounded([x for row in rig.inverse_binds[j][:3] for x in row], "inverse bind")
    # Along every chain: product of largest scale components and of parent
    # offset stretches. SPEC GAP (Validation on load): whether the chain
    # product includes the root's own parent offset is read as yes.
    chain = []
    for j in range(rig.joint_count):
        f = max(abs(c) for c in rig.rest_s[j]) * _spectral_bound(rig.parent_offsets[j])
        chain.append(f * (chain[rig.parents[j]] if rig.parents[j] >= 0 else 1.0))
        if chain[j] > MAX_CHAIN_STRETCH:
            raise RigError("joint %d: chain stretch %g" % (j, chain[j]))
    finite_bounded([c for p in rig.positions for c in p], "position")
    if rig.normals:
        finite_bounded([c for n in rig.normals for c in n], "normal")
    if rig.tangents:
        finite_bounded([c for t in rig.tangents for c in t], "tangent")
    for lat in rig.lattices:
        finite_bounded([x for row in lat["frame"][:3] for x in row], "lattice frame")
        finite_bounded([x for row in lat["frame_inv"][:3] for x in row], "lattice frame inverse")
    finite_bounded(rig.coefficients, "coefficient")
    # SPEC GAP: keys are only required finite (and increasing); no bound given.
    finite_bounded(rig.keys, "table key", float("inf"))


# ---------------------------------------------------------------------------
# Small linear algebra on nested lists (4x4 affine, column vectors)
# ---------------------------------------------------------------------------

def mat_mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(4)) for j in range(4)] for i in range(4)]


def mat_point(m, p):
    return tuple(m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2] + m[i][3] for i in range(3))


def mat_vec(m, v):
    return tuple(m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3))


def _det3(m):
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


def _cofactor3(a):
    """Cofactor matrix of a 3x3: det(A) * A^-T, the normal transform."""
    return [[a[(i + 1) % 3][(j + 1) % 3] * a[(i + 2) % 3][(j + 2) % 3]
             - a[(i + 1) % 3][(j + 2) % 3] * a[(i + 2) % 3][(j + 1) % 3]
             for j in range(3)] for i in range(3)]


def _inv_affine(m):
    det = _det3(m)
    cof = _cofactor3(m)
    inv = [[cof[j][i] / det for j in range(3)] for i in range(3)]  # A^-1 = cof^T / det
    t = [-sum(inv[i][k] * m[k][3] for k in range(3)) for i in range(3)]
    return [inv[0] + [t[0]], inv[1] + [t[1]], inv[2] + [t[2]], [0.0, 0.0, 0.0, 1.0]]


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def quat_conj(q):
    return (-q[0], -q[1], -q[2], q[3])


def quat_axis(axis, angle):
    v = [0.0, 0.0, 0.0]
    v[axis] = math.sin(angle / 2)
    return (v[0], v[1], v[2], math.cos(angle / 2))


def quat_from_euler(x, y, z):
    """Rz(z) * Ry(y) * Rx(x): X applied first (rotation_order XYZ)."""
    return quat_mul(quat_axis(2, z), quat_mul(quat_axis(1, y), quat_axis(0, x)))


def quat_matrix(q):
    x, y, z, w = q
    n = x * x + y * y + z * z + w * w
    s = 2.0 / n if n else 0.0
    return [[1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)]]


def trs_matrix(t, q, s):
    r = quat_matrix(q)
    return [[r[i][0] * s[0], r[i][1] * s[1], r[i][2] * s[2], t[i]] for i in range(3)] + [[0.0, 0.0, 0.0, 1.0]]


def euler_from_quat(q):
    """(x, y, z) with R = Rz(z) Ry(y) Rx(x): the decomposition nearest rest,
    as docs/rig-file.md (Evaluation, step 2) gives it: y = asin(-r20), x and
    z by atan2 (x = 0 within gimbal lock, |r20| >= 1 - 1e-6), then the
    rotation's other triple (x + pi, pi - y, z + pi) when |x| + |z| > pi."""
    r = quat_matrix(q)
    s = max(-1.0, min(1.0, -r[2][0]))
    y = math.asin(s)
    if abs(s) < 1 - 1e-6:
        x, z = math.atan2(r[2][1], r[2][2]), math.atan2(r[1][0], r[0][0])
    else:
        x, z = 0.0, math.atan2(-r[0][1], r[1][1])
    if abs(x) + abs(z) > math.pi:
        def half_turn(v):  # s(v) pi: -pi below 0, else +pi (-0 as +0)
            return -math.pi if v < 0 else math.pi
        x -= half_turn(x)
        y = half_turn(y) - y
        z -= half_turn(z)
    # Each in (-pi, pi]: -pi is taken as +pi.
    return tuple(v + 2 * math.pi if v <= -math.pi else v for v in (x, y, z))


def wrap_pi(a):
    """a modulo a full turn, in (-pi, pi]."""
    r = math.remainder(a, 2 * math.pi)
    return r + 2 * math.pi if r <= -math.pi else r


# ---------------------------------------------------------------------------
# Poses
# ---------------------------------------------------------------------------

class JointPose:
    """A joint's pose: Euler angles (radians) relative to rest, or an absolute
    local rotation quaternion with optional translation (manifest forms)."""

    def __init__(self, euler=None, rotation=None, translation=None):
        self.euler = tuple(euler) if euler is not None else None
        self.rotation = tuple(rotation) if rotation is not None else None
        self.translation = tuple(translation) if translation is not None else None


def pose_from_manifest(rig, manifest, entry_pose):
    """Manifest pose dict -> {rig joint index: JointPose}."""
    unit = manifest.get("angle_unit", "degree")
    # SPEC GAP (../shared/data/README.md): only "degree" is shown; "radian"
    # is assumed to be the other accepted value.
    scale = math.pi / 180.0 if unit == "degree" else 1.0
    if manifest.get("rotation_order", "XYZ") != "XYZ":
        raise RigError("rotation_order %r" % manifest.get("rotation_order"))
    pose = {}
    for name, jp in entry_pose.items():
        j = rig.joint_by_name(name)
        if "euler" in jp:
            pose[j] = JointPose(euler=[a * scale for a in jp["euler"]])
        else:
            pose[j] = JointPose(rotation=jp["rotation"], translation=jp.get("translation"))
    return pose


def _local_and_relative(rig, j, jp):
    """Posed local matrix of joint j and its rotation relative to rest."""
    t, qr, s = rig.rest_t[j], rig.rest_q[j], rig.rest_s[j]
    if jp is None:
        rel = (0.0, 0.0, 0.0, 1.0)
        q = qr
    elif jp.euler is not None:
        # T(t) * R_rest * Rz(z) * Ry(y) * Rx(x) * S(s)  (SKEL). Drivers read
        # Q from the angles in (-pi, pi] (Evaluation, step 2).
        rel = quat_from_euler(*(wrap_pi(a) for a in jp.euler))
        q = quat_mul(qr, rel)
    else:
        # An absolute rotation (+ translation) pose (Evaluation, step 1):
        # T(pose t, else rest t) * R(pose) * S(rest); the relative rotation
        # drivers read is R_rest^-1 * R(pose).
        q = jp.rotation
        if jp.translation is not None:
            t = jp.translation
        n = math.sqrt(sum(c * c for c in q))
        q = tuple(c / n for c in q)
        rel = quat_mul(quat_conj(qr), q)
    return trs_matrix(t, q, s), rel


def joint_globals(rig, pose):
    """G_j = G_parent * parent_offset_j * local_j, and relative rotations."""
    g, rels = [], []
    for j in range(rig.joint_count):
        local, rel = _local_and_relative(rig, j, pose.get(j))
        m = mat_mul(rig.parent_offsets[j], local)
        p = rig.parents[j]
        g.append(mat_mul(g[p], m) if p >= 0 else m)
        rels.append(rel)
    return g, rels


def skin_matrices(rig, globals_):
    return [mat_mul(globals_[j], rig.inverse_binds[j]) for j in range(rig.joint_count)]


# ---------------------------------------------------------------------------
# Drivers
# ---------------------------------------------------------------------------

def swing_twist(rel, axis):
    """rel = swing * twist, twist about `axis`: (twist angle, swing rotvec)."""
    # Evaluation, step 2: w >= 0; a half turn of pure swing (the component
    # along `axis` and w both 0) has no twist.
    x, y, z, w = rel
    # w >= 0; at w = 0 the first non-zero of x, y, z positive (the spec's
    # rule for a half turn's two encodings).
    lead = next((c for c in (w, x, y, z) if c != 0), 0.0)
    if lead < 0:
        x, y, z, w = -x, -y, -z, -w
    a = (x, y, z)[axis]
    n = math.hypot(a, w)
    if n < 1e-15:
        twist_angle, tq = 0.0, (0.0, 0.0, 0.0, 1.0)
    else:
        twist_angle = 2 * math.atan2(a, w)       # w >= 0, so in [-pi, pi]; wrap_pi below takes -pi to pi
        v = [0.0, 0.0, 0.0]
        v[axis] = a / n
        tq = (v[0], v[1], v[2], w / n)
    sw = quat_mul((x, y, z, w), quat_conj(tq))
    if sw[3] < 0:
        sw = tuple(-c for c in sw)
    vn = math.sqrt(sw[0] ** 2 + sw[1] ** 2 + sw[2] ** 2)
    if vn < 1e-15:
        rotvec = (0.0, 0.0, 0.0)
    else:
        ang = 2 * math.atan2(vn, sw[3])
        rotvec = tuple(c / vn * ang for c in sw[:3])
    return wrap_pi(twist_angle), rotvec


def driver_value(drv, rel):
    """The angle (radians) a driver reads from its joint's relative rotation
    (docs/rig-file.md, Evaluation, step 2): a function of the rotation only,
    however the pose wrote it."""
    axis, coord = drv["axis"], drv["coordinate"]
    if coord == COORD_EULER:
        return euler_from_quat(rel)[axis]
    twist, rotvec = swing_twist(rel, axis)
    if coord == COORD_TWIST:
        return twist
    if coord == COORD_SWING_A:
        return rotvec[(axis + 1) % 3]
    return rotvec[(axis + 2) % 3]


def driver_activations(rig, drv, angle):
    """Basis function values a_i(angle)."""
    if drv["model"] == MODEL_LINEAR:
        return [angle]
    keys = rig.keys[drv["key_offset"]:drv["key_offset"] + drv["key_count"]]
    a = [0.0] * len(keys)
    # Outside [k_0, k_{n-1}] the end key's value is held.
    if angle <= keys[0]:
        a[0] = 1.0
    elif angle >= keys[-1]:
        a[-1] = 1.0
    else:
        for i in range(len(keys) - 1):
            if keys[i] <= angle <= keys[i + 1]:
                f = (angle - keys[i]) / (keys[i + 1] - keys[i])
                a[i], a[i + 1] = 1.0 - f, f
                break
    return a


# ---------------------------------------------------------------------------
# Lattice bases
# ---------------------------------------------------------------------------

def bernstein(deg, s):
    """[(index, value, derivative)] of the degree-deg Bernstein polynomials."""
    out = []
    for i in range(deg + 1):
        c = math.comb(deg, i)
        val = c * s ** i * (1 - s) ** (deg - i)
        # d/ds C s^i (1-s)^(n-i) = C (i s^(i-1) (1-s)^(n-i) - (n-i) s^i (1-s)^(n-i-1))
        d = 0.0
        if i > 0:
            d += c * i * s ** (i - 1) * (1 - s) ** (deg - i)
        if i < deg:
            d -= c * (deg - i) * s ** i * (1 - s) ** (deg - i - 1)
        out.append((i, val, d))
    return out


def bspline(divs, s):
    """[(index, value, derivative)] of the four non-zero uniform cubic
    B-spline functions at lattice coordinate s (spec's formulas)."""
    u = divs * s
    j = min(max(math.floor(u), 0), divs - 1)
    t = u - j
    vals = ((1 - t) ** 3 / 6, (3 * t ** 3 - 6 * t ** 2 + 4) / 6,
            (-3 * t ** 3 + 3 * t ** 2 + 3 * t + 1) / 6, t ** 3 / 6)
    ders = (-(1 - t) ** 2 / 2, (9 * t ** 2 - 12 * t) / 6,
            (-9 * t ** 2 + 6 * t + 3) / 6, t ** 2 / 2)
    return [(j + k, vals[k], ders[k] * divs) for k in range(4)]


def lattice_coords(lat, p):
    return mat_point(lat["frame_inv"], p)


def inside(stu):
    # Evaluation, step 4: inside when every coordinate is in
    # [-1e-6, 1 + 1e-6] (faces included).
    return all(-1e-6 <= c <= 1.0 + 1e-6 for c in stu)


def lattice_basis(lat, stu):
    f = bernstein if lat["basis"] == BASIS_BERNSTEIN else bspline
    return [f(d, c) for d, c in zip(lat["divisions"], stu)]


# ---------------------------------------------------------------------------
# Evaluation
# ---------------------------------------------------------------------------

def control_displacements(rig, rels):
    """Per lattice, the displacement d_k of every control point:
    d_k = sum over the lattice's drivers of sum_i a_i(angle) c_ik."""
    out = []
    for li, lat in enumerate(rig.lattices):
        ps, pt, pu = control_counts(lat)
        out.append([[0.0, 0.0, 0.0] for _ in range(ps * pt * pu)])
    for drv in rig.drivers:
        angle = driver_value(drv, rels[drv["joint"]])
        acts = driver_activations(rig, drv, angle)
        disp = out[drv["lattice"]]
        n_cp = len(disp)
        base = drv["coef_offset"]
        # Layout: 3 coefficients (x, y, z) per control point per basis
        # function, basis after basis.
        for i, a in enumerate(acts):
            if a == 0.0:
                continue
            off = base + 3 * n_cp * i
            c = rig.coefficients
            for k in range(n_cp):
                d = disp[k]
                d[0] += a * c[off + 3 * k]
                d[1] += a * c[off + 3 * k + 1]
                d[2] += a * c[off + 3 * k + 2]
    return out


def ffd(rig, disp, p, want_jacobian=False):
    """D(p) summed over the lattices containing p (Evaluation, step 4: each
    evaluated at the rest bind position p), and optionally dD/dp."""
    total = [0.0, 0.0, 0.0]
    jac = [[0.0] * 3 for _ in range(3)]
    for lat, d in zip(rig.lattices, disp):
        stu = lattice_coords(lat, p)
        if not inside(stu):
            continue
        ps, pt, _ = control_counts(lat)
        bs, bt, bu = lattice_basis(lat, stu)
        dl = [[0.0] * 3 for _ in range(3)]  # d D / d(s, t, u), columns
        for k, vk, dk in bu:
            for j, vj, dj in bt:
                for i, vi, di in bs:
                    c = d[i + ps * (j + pt * k)]
                    w = vi * vj * vk
                    for a in range(3):
                        total[a] += w * c[a]
                    if want_jacobian:
                        g = (di * vj * vk, vi * dj * vk, vi * vj * dk)
                        for a in range(3):
                            for b in range(3):
                                dl[a][b] += c[a] * g[b]
        if want_jacobian:
            fi = lat["frame_inv"]
            for a in range(3):
                for b in range(3):
                    jac[a][b] += sum(dl[a][c] * fi[c][b] for c in range(3))
    return total, jac


def evaluate(rig, pose, with_normals=False):
    """Deformed positions (and normals, tangents) for a pose.

    pose: {rig joint index: JointPose}; joints left out keep rest.
    Position: x = sum_k w_k M_k p', p' = p + D(p), M_k = G_j IBM_j (the
    WGHT section's "FFD-corrected bind position p'").

    Normals and tangents as docs/rig-file.md's Evaluation (steps 5, 6)
    gives them: to first order in the FFD's gradient G = dD/dp,
    n' = n - G^T n and t' = t + G t, then the blended matrix's linear part,
    normalised (tangent w kept). check_rig.py compares positions and
    normals with `skinffd eval`'s OBJs (`v` and `vn` lines)."""
    g, rels = joint_globals(rig, pose)
    mats = skin_matrices(rig, g)
    disp = control_displacements(rig, rels)
    want_j = with_normals and (rig.normals is not None)
    positions, normals, tangents = [], [], []
    for v in range(rig.vertex_count):
        p = rig.positions[v]
        d, jac = ffd(rig, disp, p, want_j)
        pp = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
        blend = [[0.0] * 4 for _ in range(3)]
        for j, w in rig.weights(v):
            m = mats[j]
            for a in range(3):
                for b in range(4):
                    blend[a][b] += w * m[a][b]
        positions.append(tuple(blend[a][0] * pp[0] + blend[a][1] * pp[1] + blend[a][2] * pp[2] + blend[a][3]
                               for a in range(3)))
        if want_j:
            lin = [row[:3] for row in blend]
            n = rig.normals[v]
            gtn = tuple(sum(jac[c][r] * n[c] for c in range(3)) for r in range(3))  # G^T n
            n1 = tuple(n[r] - gtn[r] for r in range(3))
            normals.append(_normalise(_apply3(lin, n1)))
            if rig.tangents is not None:
                t = rig.tangents[v]
                gt = _apply3(jac, t[:3])
                t1 = tuple(t[r] + gt[r] for r in range(3))
                tangents.append(_normalise(_apply3(lin, t1)) + (t[3],))
    if not with_normals:
        return positions
    return positions, (normals or None), (tangents or None)


def _apply3(m, v):
    return tuple(m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2] for i in range(3))


def _normalise(v):
    n = math.sqrt(sum(c * c for c in v))
    return tuple(c / n for c in v) if n else tuple(v)


# ---------------------------------------------------------------------------
# Manifest helpers
# ---------------------------------------------------------------------------

def load_manifest(path):
    with open(path) as f:
        m = json.load(f)
    if m.get("format") != "skinffd-examples" or m.get("version") != 1:
        raise RigError("%s: not a skinffd-examples v1 manifest" % path)
    return m


def _read_obj_triples(path, tag):
    """The first three numbers of every OBJ line starting with `tag`, in order."""
    out = []
    with open(path) as f:
        for line in f:
            parts = line.split()
            if parts and parts[0] == tag:
                out.append(tuple(float(x) for x in parts[1:4]))
    return out


def read_obj_positions(path):
    """Vertex positions of an OBJ: only `v` lines count."""
    return _read_obj_triples(path, "v")


def read_obj_normals(path):
    """Vertex normals of an OBJ: its `vn` lines, in order."""
    return _read_obj_triples(path, "vn")


def bbox_diagonal(points):
    lo = [min(p[a] for p in points) for a in range(3)]
    hi = [max(p[a] for p in points) for a in range(3)]
    return math.sqrt(sum((h - l) ** 2 for h, l in zip(hi, lo)))
