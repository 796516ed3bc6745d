"""h3d's PNG writer (formats/png.hpp, through tests/support/npy_tool.cpp --png) against a decoder
written here in pure Python (zlib, struct): chunk CRCs, the IHDR fields, the five row filters, and
every pixel, for random, figure-like, 1x1, odd-sized and wide images. Exit 77 (skip) without
Python's zlib or the tool."""
import os
import random
import struct
import subprocess
import sys
import tempfile

try:
    import zlib
except ImportError:
    print("python3 has no zlib module: skipped")
    sys.exit(77)

tool = os.path.join(os.environ.get("H3D_TOOLS_DIR", ""), "h3d_npy_tool")
if not os.path.exists(tool):
    print("h3d_npy_tool missing: skipped")
    sys.exit(77)


def write_npy(path, h, w, pixels):
    header = "{'descr': '|u1', 'fortran_order': False, 'shape': (%d, %d, 3), }" % (h, w)
    pad = 64 - (10 + len(header) + 1) % 64
    header += " " * pad + "\n"
    with open(path, "wb") as f:
        f.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode("latin1"))
        f.write(bytes(pixels))


def paeth(a, b, c):
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else (b if pb <= pc else c)


def decode_png(data):
    """(width, height, RGB bytes, filter types) of an 8-bit RGB non-interlaced PNG."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "signature"
    at, idat, ihdr, end = 8, b"", None, False
    while at < len(data):
        n, kind = struct.unpack(">I4s", data[at:at + 8])
        body = data[at + 8:at + 8 + n]
        (crc,) = struct.unpack(">I", data[at + 8 + n:at + 12 + n])
        assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, "CRC of %s" % kind
        at += 12 + n
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            end = True
            break
        else:
            raise AssertionError("unexpected chunk %r" % kind)
    assert ihdr and end and at == len(data), "IHDR/IEND"
    w, h, depth, colour, comp, filt, interlace = ihdr
    assert (depth, colour, comp, filt, interlace) == (8, 2, 0, 0, 0), ihdr
    raw = zlib.decompress(idat)
    stride = 3 * w
    assert len(raw) == h * (stride + 1), "inflated size"
    out, prev, filters = bytearray(), bytearray(stride), []
    for y in range(h):
        f = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
        filters.append(f)
        for i in range(stride):
            a = line[i - 3] if i >= 3 else 0
            b = prev[i]
            c = prev[i - 3] if i >= 3 else 0
            pred = [0, a, b, (a + b) // 2, paeth(a, b, c)][f]
            line[i] = (line[i] + pred) & 0xFF
        out += line
        prev = line
    return w, h, bytes(out), filters


def figure(w, h):
    px = bytearray(b"\xff" * (3 * w * h))
    for y in range(h):
        for x in range(w):
            o = 3 * (y * w + x)
            if y % 11 == 2 or x % 23 == 4:
                px[o:o + 3] = b"\x28\x28\x28"
            if y > h // 2:
                px[o:o + 3] = bytes(((x * 3) & 255, (y * 5) & 255, (x + y) & 255))
    return px


rng = random.Random(3)
cases = [
    ("1x1", 1, 1, bytes([200, 10, 77])),
    ("noise 7x5", 7, 5, bytes(rng.randrange(256) for _ in range(3 * 7 * 5))),
    ("noise 64x33", 64, 33, bytes(rng.randrange(256) for _ in range(3 * 64 * 33))),
    ("figure 301x97", 301, 97, figure(301, 97)),
    ("wide 2500x2", 2500, 2, figure(2500, 2)),
    ("tall 3x700", 3, 700, figure(3, 700)),
]
failures = 0
with tempfile.TemporaryDirectory(dir=os.environ.get("H3D_TEST_TMP")) as d:
    all_filters = set()
    for name, w, h, px in cases:
        src, dst = os.path.join(d, "in.npy"), os.path.join(d, "out.png")
        write_npy(src, h, w, px)
        r = subprocess.run([tool, "--png", src, dst], capture_output=True, text=True)
        if r.returncode != 0:
            print("FAIL %s: the tool failed: %s" % (name, r.stderr.strip()))
            failures += 1
            continue
        try:
            gw, gh, got, filters = decode_png(open(dst, "rb").read())
        except (AssertionError, zlib.error) as e:
            print("FAIL %s: not a valid PNG: %s" % (name, e))
            failures += 1
            continue
        all_filters.update(filters)
        if (gw, gh) != (w, h) or got != bytes(px):
            print("FAIL %s: size %dx%d or pixels differ" % (name, gw, gh))
            failures += 1
    if len(all_filters) < 3:
        print("FAIL: only filters %s used over all images" % sorted(all_filters))
        failures += 1
    # A damaged input is a clean error naming the file.
    bad = os.path.join(d, "bad.npy")
    write_npy(bad, 2, 2, bytes(12))
    open(bad, "r+b").truncate(70)
    r = subprocess.run([tool, "--png", bad, os.path.join(d, "x.png")], capture_output=True, text=True)
    if r.returncode != 1 or "bad.npy" not in r.stderr:
        print("FAIL truncated input: rc %d, %s" % (r.returncode, r.stderr.strip()))
        failures += 1
print("png interop: %d failures" % failures)
sys.exit(1 if failures else 0)
