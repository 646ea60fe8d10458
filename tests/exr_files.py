"""A small OpenEXR reader for the tests (numpy + zlib): single- or multi-part scanline files
(Blender writes one part per pass) with NONE, ZIPS or ZIP compression, every channel as float32
(H, W). Enough to check what Blender writes without another dependency; refuses what it does not
handle."""

import struct
import zlib

import numpy as np

MAGIC = 20000630
PIXEL_DTYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
LINES_PER_CHUNK = {0: 1, 2: 1, 3: 16}  # NONE, ZIPS, ZIP


TILED, DEEP, MULTIPART = 0x200, 0x800, 0x1000


def _headers(data):
    """The part headers (attribute name → (type, raw bytes)) and the offset after them."""
    magic, version = struct.unpack_from("<ii", data, 0)
    if magic != MAGIC:
        raise ValueError("not an OpenEXR file")
    if version & (TILED | DEEP):
        raise ValueError(f"unsupported OpenEXR flags {version:#x}: tiled or deep")
    pos, headers = 8, []
    while True:
        attrs, pos = _header(data, pos)
        headers.append(attrs)
        if not version & MULTIPART:
            return headers, pos, False
        if data[pos] == 0:  # an empty header ends the list of parts
            return headers, pos + 1, True


def _header(data, pos):
    attrs = {}
    while data[pos] != 0:
        name_end = data.index(b"\0", pos)
        type_end = data.index(b"\0", name_end + 1)
        name, kind = data[pos:name_end].decode(), data[name_end + 1:type_end].decode()
        (size,) = struct.unpack_from("<i", data, type_end + 1)
        value = data[type_end + 5:type_end + 5 + size]
        attrs[name] = (kind, value)
        pos = type_end + 5 + size
    return attrs, pos + 1


def _channels(raw):
    out, pos = [], 0
    while raw[pos] != 0:
        end = raw.index(b"\0", pos)
        name = raw[pos:end].decode()
        pixel_type, _, xs, ys = struct.unpack_from("<iI ii", raw, end + 1)
        if (xs, ys) != (1, 1):
            raise ValueError(f"channel {name}: subsampled channels are not supported")
        out.append((name, PIXEL_DTYPES[pixel_type]))
        pos = end + 1 + 16
    return out


def _unzip(chunk, raw_size):
    if len(chunk) == raw_size:  # stored uncompressed when compression would not help
        return np.frombuffer(chunk, np.uint8)
    t = np.frombuffer(zlib.decompress(chunk), np.uint8).astype(np.int64)
    t[1:] -= 128
    t = (np.cumsum(t) % 256).astype(np.uint8)  # undo the byte predictor
    half = (len(t) + 1) // 2
    out = np.empty_like(t)
    out[0::2], out[1::2] = t[:half], t[half:]  # undo the split into two halves
    return out


def read(path):
    """{channel name: float32 (H, W)} over all parts, and the part headers' raw attributes."""
    data = open(path, "rb").read()
    headers, pos, multipart = _headers(data)
    parts = []
    for attrs in headers:
        compression = attrs["compression"][1][0]
        if compression not in LINES_PER_CHUNK:
            raise ValueError(f"unsupported OpenEXR compression {compression}")
        x0, y0, x1, y1 = struct.unpack("<iiii", attrs["dataWindow"][1])
        chunks = -(-(y1 - y0 + 1) // LINES_PER_CHUNK[compression])
        parts.append((_channels(attrs["channels"][1]), compression, (x0, y0, x1, y1), chunks))
    planes = {}
    for channels, compression, (x0, y0, x1, y1), chunks in parts:
        offsets = struct.unpack_from(f"<{chunks}Q", data, pos)
        pos += 8 * chunks
        width, height = x1 - x0 + 1, y1 - y0 + 1
        out = {name: np.empty((height, width), np.float32) for name, _ in channels}
        for offset in offsets:
            offset += 4 if multipart else 0  # the part number
            y, size = struct.unpack_from("<ii", data, offset)
            n = min(LINES_PER_CHUNK[compression], y1 + 1 - y)
            raw_size = n * width * sum(dt.itemsize for _, dt in channels)
            chunk = data[offset + 8:offset + 8 + size]
            block = np.frombuffer(chunk, np.uint8) if compression == 0 else _unzip(chunk, raw_size)
            at = 0
            for row in range(n):  # per scanline, channels in header (alphabetical) order
                for name, dt in channels:
                    nbytes = width * dt.itemsize
                    out[name][y - y0 + row] = block[at:at + nbytes].view(dt)
                    at += nbytes
        planes.update(out)
    return planes, headers
