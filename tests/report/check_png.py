# SPDX-License-Identifier: MIT
# Checks that a PNG shows a picture: decodes it (8-bit RGB/RGBA, no
# interlace, as Chromium and Blender write them) with zlib and the PNG
# filters alone, then requires a share of pixels that are not the
# background (the top-left pixel's colour) and, for each RGB=COUNT given, at
# least COUNT pixels within 24 per channel of that colour.
#
#   check_png.py FILE MIN_SHARE [RRGGBB=COUNT ...]
import struct
import sys
import zlib


def decode(path):
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise SystemExit(f"{path}: not a PNG")
    pos, idat, header = 8, b"", None
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + length
    width, height, depth, color, _, _, interlace = header
    if depth != 8 or color not in (2, 6) or interlace:
        raise SystemExit(f"{path}: expected 8-bit RGB or RGBA without interlace, got depth {depth} type {color}")
    channels = 3 if color == 2 else 4
    raw, stride = zlib.decompress(idat), width * channels
    rows, previous = [], bytearray(stride)
    for y in range(height):
        kind, line = raw[y * (stride + 1)], bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        for i in range(stride):
            a = line[i - channels] if i >= channels else 0
            b = previous[i]
            c = previous[i - channels] if i >= channels else 0
            if kind == 1:
                line[i] = (line[i] + a) & 255
            elif kind == 2:
                line[i] = (line[i] + b) & 255
            elif kind == 3:
                line[i] = (line[i] + (a + b) // 2) & 255
            elif kind == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else b if pb <= pc else c)) & 255
        rows.append(line)
        previous = line
    return width, height, [tuple(r[x * channels:x * channels + 3]) for r in rows for x in range(width)]


def main():
    path, share = sys.argv[1], float(sys.argv[2])
    width, height, pixels = decode(path)
    background = pixels[0]
    other = sum(1 for p in pixels if max(abs(p[i] - background[i]) for i in range(3)) > 8)
    print(f"{path}: {width}x{height}, {other / len(pixels):.1%} not background {background}")
    ok = other / len(pixels) >= share
    for wanted in sys.argv[3:]:
        rgb, count = wanted.split("=")
        target = tuple(int(rgb[i:i + 2], 16) for i in (0, 2, 4))
        near = sum(1 for p in pixels if max(abs(p[i] - target[i]) for i in range(3)) <= 24)
        print(f"  #{rgb}: {near} pixels (want >= {count})")
        ok = ok and near >= int(count)
    return 0 if ok else 1


sys.exit(main())
