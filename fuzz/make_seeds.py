#!/usr/bin/env python3
"""Writes the crafted seeds of the `vdb` and `nanovdb` fuzz targets into fuzz/corpus/.

The sample files in tests/data and assets are megabytes; these are the smallest files that
reach every part of the readers: one leaf under one internal node of each level, root and
internal tiles, every per-node compression flag, half, float and double values, zip and
Blosc (LZ4, zlib, stored) chunks, several grids, an instance grid and each transform kind.
Run it from anywhere: `python3 fuzz/make_seeds.py`.
"""

import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))


def u8(v):
    return struct.pack("<B", v)


def u16(v):
    return struct.pack("<H", v)


def u32(v):
    return struct.pack("<I", v)


def i32(v):
    return struct.pack("<i", v)


def i64(v):
    return struct.pack("<q", v)


def u64(v):
    return struct.pack("<Q", v)


def f32(v):
    return struct.pack("<f", v)


def f64(v):
    return struct.pack("<d", v)


def half(v):
    return struct.pack("<e", v)


def string(s):
    b = s.encode()
    return u32(len(b)) + b


def mask(bits, words):
    m = [0] * words
    for n in bits:
        m[n >> 6] |= 1 << (n & 63)
    return b"".join(u64(w) for w in m)


def popcount(bits):
    return len(set(bits))


def blosc_chunk(data, typesize, codec):
    """One Blosc 1 chunk of one block: codec 'lz4' (stored split-free), 'zlib' or 'memcpy'."""
    if codec == "memcpy":
        body = data
        flags = 0x2
        header = bytes([2, 1, flags, typesize]) + u32(len(data)) + u32(len(data)) + u32(16 + len(body))
        return header + body
    # No shuffle and no split keeps the chunk simple: one stream per block.
    if codec == "zlib":
        stream = zlib.compress(data)
        code = 3
    else:
        # An LZ4 block of only literals: token, length bytes, the literals.
        n = len(data)
        if n < 15:
            stream = bytes([n << 4]) + data
        else:
            rest = n - 15
            ext = b""
            while rest >= 255:
                ext += b"\xff"
                rest -= 255
            stream = bytes([0xF0]) + ext + bytes([rest]) + data
        code = 1
    flags = 0x10 | (code << 5)
    block = u32(len(stream)) + stream
    starts = u32(16 + 4)
    total = 16 + 4 + len(block)
    header = bytes([2, 1, flags, typesize]) + u32(len(data)) + u32(len(data)) + u32(total)
    return header + starts + block


# ---------------------------------------------------------------------------------------
# OpenVDB.

ZIP, ACTIVE_MASK, BLOSC = 0x1, 0x2, 0x4


class Vdb:
    """Writes the values of nodes the way `TreeReader::values` reads them."""

    def __init__(self, compression, value_size, halves, blosc_codec="lz4"):
        self.compression = compression
        self.value_size = value_size
        self.half = halves
        self.blosc_codec = blosc_codec

    def full(self, v):
        return f64(v) if self.value_size == 8 else f32(v)

    def data(self, values):
        if self.half:
            raw = b"".join(half(v) for v in values)
            if not values:
                return b""
        else:
            raw = b"".join(self.full(v) for v in values)
        if self.compression & BLOSC:
            if not raw:
                return i64(0)
            typesize = 2 if self.half else self.value_size
            chunk = blosc_chunk(raw, typesize, self.blosc_codec)
            return i64(len(chunk)) + chunk
        if self.compression & ZIP:
            if not raw:
                return i64(0)
            if len(raw) < 64:
                # Small arrays are stored uncompressed: a negative size.
                return i64(-len(raw)) + raw
            z = zlib.compress(raw)
            return i64(len(z)) + z
        return raw

    def values(self, count, active, value_of, flag=0, inactive=(), selection=None):
        """`count` values; `active` the value-mask bits; `value_of(i)` each value."""
        out = u8(flag)
        for v in inactive:
            out += self.full(v)
        if selection is not None:
            out += mask(selection, count // 64)
        masked = self.compression & ACTIVE_MASK and flag != 6
        idx = sorted(set(active)) if masked else range(count)
        out += self.data([value_of(i) for i in idx])
        return out


def grid_body(w, meta, transform, background, root_tiles, children):
    """children: list of (origin, upper) where upper = (upper_tiles, lowers); lowers: list of
    (slot, lower_tiles, leaves); leaves: list of (slot, active bits, value fn, flag args)."""
    out = u32(w.compression)
    out += u32(len(meta))
    for key, typ, value in meta:
        out += string(key) + string(typ) + u32(len(value)) + value
    out += transform
    out += i32(1) + w.full(background)
    out += u32(len(root_tiles)) + u32(len(children))
    for origin, value, active in root_tiles:
        out += b"".join(i32(c) for c in origin) + w.full(value) + u8(active)
    leaf_buffers = []
    for origin, (upper_tiles, lowers) in children:
        out += b"".join(i32(c) for c in origin)
        child_bits = [slot for slot, _, _ in lowers]
        tile_active = [slot for slot, _, active in upper_tiles if active]
        tiles = {slot: value for slot, value, _ in upper_tiles}
        out += mask(child_bits, 512) + mask(tile_active, 512)
        out += w.values(32768, tile_active, lambda i: tiles.get(i, background))
        for _, lower_tiles, leaves in lowers:
            child_bits = [slot for slot, _, _, _ in leaves]
            tile_active = [slot for slot, _, active in lower_tiles if active]
            tiles4 = {slot: value for slot, value, _ in lower_tiles}
            out += mask(child_bits, 64) + mask(tile_active, 64)
            out += w.values(4096, tile_active, lambda i: tiles4.get(i, background))
            for _, bits, value_of, flag_args in leaves:
                out += mask(bits, 8)
                leaf_buffers.append((bits, value_of, flag_args))
    for bits, value_of, flag_args in leaf_buffers:
        out += mask(bits, 8)
        out += w.values(512, bits, value_of, **flag_args)
    return out


def uniform_scale(s):
    return string("UniformScaleMap") + f64(s) * 3 + b"\0" * 96


def scale_translate(t, s):
    return string("ScaleTranslateMap") + b"".join(f64(v) for v in t) + b"".join(f64(v) for v in s) + b"\0" * 96


def translation(t):
    return string("TranslationMap") + b"".join(f64(v) for v in t)


def affine(s, t):
    m = [s[0], 0, 0, 0, 0, s[1], 0, 0, 0, 0, s[2], 0, t[0], t[1], t[2], 1]
    return string("AffineMap") + b"".join(f64(v) for v in m)


def vdb_file(grids, version=224):
    """grids: list of (name, type, parent, body)."""
    out = u64(0x56444220) + u32(version) + u32(9) + u32(0) + u8(1)
    out += b"0123456789abcdef0123456789abcdef0123"
    out += u32(1) + string("creator") + string("string") + string("kasumi fuzz seeds")
    out += i32(len(grids))
    for name, typ, parent, body in grids:
        out += string(name) + string(typ) + string(parent)
        start = len(out) + 24
        out += i64(start) + i64(start) + i64(start + len(body))
        out += body
    return out


def meta(cls, name):
    return [("class", "string", cls.encode()), ("name", "string", name.encode()), ("file_bbox_min", "vec3i", b"\0" * 12)]


def leaf(slot, bits, value_of, **flag_args):
    return (slot, bits, value_of, flag_args)


def vdb_seeds():
    seeds = {}
    ramp = lambda i: 0.1 + (i % 17) / 17.0  # noqa: E731
    some = list(range(0, 512, 3))

    # Float fog volume, active-mask compression, one leaf at the origin.
    w = Vdb(ACTIVE_MASK, 4, False)
    body = grid_body(
        w, meta("fog volume", "density"), uniform_scale(0.1), 0.0, [],
        [((0, 0, 0), ([], [(0, [], [leaf(0, some, ramp)])]))],
    )
    seeds["fog-float.vdb"] = vdb_file([("density", "Tree_float_5_4_3", "", body)])

    # Half-float level set, zip, a translated map; leaves with flags 2..5 and a lower tile.
    w = Vdb(ZIP | ACTIVE_MASK, 4, True)
    sdf = lambda i: (i % 64) / 16.0 - 2.0  # noqa: E731
    leaves = [
        leaf(0, some, sdf, flag=4, inactive=[-0.3], selection=list(range(1, 512, 5))),
        leaf(1, list(range(64)), sdf, flag=5, inactive=[-0.3, 0.3], selection=list(range(100, 200))),
        leaf(8, list(range(0, 512, 2)), sdf, flag=3, selection=[]),
        leaf(64, [7, 8, 9], sdf, flag=2, inactive=[0.3]),
    ]
    body = grid_body(
        w, meta("level set", "surface"), scale_translate((1.0, -2.0, 0.5), (0.05, 0.05, 0.05)), 0.3, [],
        [((-4096, 0, 0), ([], [(4095, [(5, -0.3, True)], leaves)]))],
    )
    seeds["levelset-half-zip.vdb"] = vdb_file([("surface", "Tree_float_5_4_3_HalfFloat", "", body)])

    # Double density and temperature, Blosc (LZ4), tiles at every level, an instance.
    w = Vdb(BLOSC | ACTIVE_MASK, 8, False)
    dens = grid_body(
        w, meta("fog volume", "density"), translation((0.0, 0.0, 0.0)), 0.0,
        [((4096, 0, 0), 0.0, 0)],
        [((0, 0, 0), ([(1, 0.5, False)], [(0, [(3, 0.25, True)], [leaf(0, list(range(512)), ramp, flag=6)])]))],
    )
    temp = grid_body(
        w, meta("fog volume", "temperature"), translation((0.0, 0.0, 0.0)), 300.0, [],
        [((0, 0, 0), ([], [(0, [], [leaf(0, some, lambda i: 300.0 + i)])]))],
    )
    inst = u32(w.compression) + u32(0) + translation((0.0, 0.0, 0.0))
    seeds["two-grids-double-blosc.vdb"] = vdb_file([
        ("density", "Tree_double_5_4_3", "", dens),
        ("temperature", "Tree_double_5_4_3", "", temp),
        ("copy", "Tree_double_5_4_3", "density", inst),
    ])

    # Blosc with zlib and stored chunks, an axis-aligned AffineMap, an active root tile.
    for codec in ("zlib", "memcpy"):
        halves = codec == "zlib"
        w = Vdb(BLOSC | ACTIVE_MASK, 4, halves, codec)
        body = grid_body(
            w, meta("", "density"), affine((0.2, 0.2, 0.4), (1.0, 2.0, 3.0)), 0.0,
            [((0, 0, 4096), 1.0, 0)] if codec == "memcpy" else [],
            [((0, 4096, 0), ([], [(0, [], [leaf(511, [0, 511], ramp, flag=0)])]))],
        )
        typ = "Tree_float_5_4_3_HalfFloat" if halves else "Tree_float_5_4_3"
        seeds[f"blosc-{codec}.vdb"] = vdb_file([("density", typ, "", body)], version=222)

    # Refused kinds: a vector grid and a point grid, read only as far as their type.
    body = u32(ACTIVE_MASK) + u32(0) + uniform_scale(1.0)
    seeds["refused-types.vdb"] = vdb_file([
        ("v", "Tree_vec3s_5_4_3", "", body),
        ("points", "Tree_ptdataidx32_ptdata_5_4_3", "", body),
    ])
    return seeds


# ---------------------------------------------------------------------------------------
# NanoVDB.

GRID_DATA, TREE_DATA, ROOT_DATA, ROOT_TILE = 672, 64, 64, 32
UPPER = 32 + 2 * 4096 + 32 + 32768 * 8
LOWER = 32 + 2 * 512 + 32 + 4096 * 8
LEAF = 96 + 512 * 4
VERSION = (32 << 21) | (6 << 10) | 0


def root_key(origin):
    x, y, z = (c & 0xFFFFFFFF for c in origin)
    return ((x >> 12) << 42) | ((y >> 12) << 21) | (z >> 12)


def nano_grid(name, cls, gtype, scale, trans, background, tiles, with_child):
    """A grid buffer: GridData, TreeData, root with `tiles` (origin, value, active) and,
    with `with_child`, one upper node at the origin holding one lower node and one leaf."""
    buf = bytearray(GRID_DATA + TREE_DATA)
    buf[0:8] = b"NanoVDB0"
    nb = name.encode()[:255]
    buf[40:40 + len(nb)] = nb
    m = [scale[0], 0, 0, 0, scale[1], 0, 0, 0, scale[2]]
    buf[384:384 + 72] = b"".join(f64(v) for v in m)
    buf[528:552] = b"".join(f64(v) for v in trans)
    buf[632:636] = u32(cls)
    buf[636:640] = u32(gtype)
    # The root follows the tree data: offset from the tree data's start.
    root_off = TREE_DATA
    buf[GRID_DATA + 24:GRID_DATA + 32] = i64(root_off)
    entries = list(tiles) + ([((0, 0, 0), None, True)] if with_child else [])
    root = bytearray(ROOT_DATA)
    root[24:28] = u32(len(entries))
    root[28:32] = f32(background)
    table = bytearray()
    root_size = ROOT_DATA + ROOT_TILE * len(entries)
    for origin, value, active in entries:
        child = root_size if value is None else 0
        table += u64(root_key(origin)) + i64(child) + u32(1 if active else 0) + f32(value or 0.0) + b"\0" * 8
    buf += root + table
    if with_child:
        upper = bytearray(UPPER)
        # Value mask at 32, child mask at 32 + 4096, table after 32 more bytes.
        upper[32:32 + 4096] = mask([], 512)
        upper[32 + 4096:32 + 8192] = mask([0], 512)
        ut = 32 + 8192 + 32
        upper[ut:ut + 8] = i64(UPPER)
        upper[ut + 8:ut + 12] = f32(0.5)
        upper[ut + 16:ut + 20] = f32(0.25)
        lower = bytearray(LOWER)
        lower[32:32 + 512] = mask([3], 64)
        lower[32 + 512:32 + 1024] = mask([0], 64)
        lt = 32 + 1024 + 32
        lower[lt:lt + 8] = i64(LOWER)
        lower[lt + 24:lt + 28] = f32(0.75)
        leaf_node = bytearray(LEAF)
        leaf_node[16:16 + 64] = mask(range(0, 512, 3), 8)
        leaf_node[96:] = b"".join(f32(0.1 + (i % 9) / 9.0) for i in range(512))
        buf += upper + lower + leaf_node
    return bytes(buf)


def nano_file(grids):
    """grids: list of (name, buffer, codec)."""
    out = b"NanoVDB0" + u32(VERSION) + u16(len(grids)) + u16(0)
    for name, buf, codec in grids:
        if codec == 0:
            data = buf
        elif codec == 1:
            z = zlib.compress(buf, 9)
            data = u64(len(z)) + z
        else:
            data = b""
            for k in range(0, len(buf), 1 << 17):
                chunk = blosc_chunk(buf[k:k + (1 << 17)], 4, "zlib")
                data += u64(len(chunk)) + chunk
        nb = name.encode() + b"\0" if name else b""
        meta = bytearray(176)
        meta[0:8] = u64(len(buf))
        meta[8:16] = u64(len(data))
        meta[136:140] = u32(len(nb))
        meta[168:170] = u16(codec)
        out += bytes(meta) + nb + data
    return out


def nano_seeds():
    seeds = {}
    tree = nano_grid("density", 2, 1, (0.1, 0.1, 0.1), (0.0, 1.0, 2.0), 0.0, [((4096, 0, 0), 0.0, False)], True)
    seeds["fog-zip.nvdb"] = nano_file([("density", tree, 1)])
    seeds["fog-blosc.nvdb"] = nano_file([("", tree, 2)])
    temp = nano_grid("temperature", 2, 1, (0.1, 0.1, 0.1), (0.0, 1.0, 2.0), 300.0, [], True)
    seeds["density-temperature.nvdb"] = nano_file([("density", tree, 1), ("temperature", temp, 1)])
    # Root tiles only: small enough to store raw.
    tiles = nano_grid("surface", 1, 1, (0.5, 0.5, 0.5), (0.0, 0.0, 0.0), 0.2,
                      [((0, 0, 0), -0.5, True), ((-4096, 4096, 0), 0.2, False)], False)
    seeds["levelset-tiles-raw.nvdb"] = nano_file([("surface", tiles, 0)])
    vector = nano_grid("v", 2, 6, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 0.0, [], False)
    seeds["vector-raw.nvdb"] = nano_file([("v", vector, 0)])
    return seeds


def main():
    for target, seeds in (("vdb", vdb_seeds()), ("nanovdb", nano_seeds())):
        folder = os.path.join(HERE, "corpus", target)
        os.makedirs(folder, exist_ok=True)
        for name, data in seeds.items():
            # The targets load the only grid of an even-length input and `density` with
            # `temperature` from an odd-length one; the readers ignore a trailing byte.
            named = "temperature" in name or "two-grids" in name
            if len(data) % 2 != named:
                data += b"\0"
            with open(os.path.join(folder, name), "wb") as f:
                f.write(data)
            print(f"{target}/{name}: {len(data)} bytes")


if __name__ == "__main__":
    main()
