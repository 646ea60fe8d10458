"""sdfm tensor files (safetensors + JSON metadata) read and written with numpy alone, so tests
can make hostile or hand-built files and check written ones independently of the Rust code."""

import json
import struct
import zlib

import numpy as np

DTYPES = {"F32": np.float32, "I32": np.int32, "U8": np.uint8}


CHECKSUM_KEY = "file_crc32"
PLACEHOLDER = b"________"


def write(path, tensors, metadata, sealed=True):
    """Writes `tensors` (name -> float32/int32 array, in order) with `metadata` (str -> str),
    sealed with the whole-file checksum as sdfm seals it (docs/model-format.md) unless `sealed`
    is False (a file from before checksums)."""
    if sealed:
        metadata = {**metadata, CHECKSUM_KEY: PLACEHOLDER.decode()}
    header, blobs, offset = {"__metadata__": metadata}, [], 0
    for name, array in tensors.items():
        data = np.ascontiguousarray(array).tobytes()
        dtype = {np.dtype(np.float32): "F32", np.dtype(np.int32): "I32"}[array.dtype]
        header[name] = {"dtype": dtype, "shape": list(array.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    data = header_bytes(header) + b"".join(blobs)
    with open(path, "wb") as f:
        f.write(seal(data) if sealed else data)


def header_bytes(header):
    """The 8-byte length and the JSON header, compact and space-padded as sdfm writes it."""
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * ((8 - (len(text) + 8) % 8) % 8)
    return struct.pack("<Q", len(text)) + text


def seal(data):
    """`data` (a whole tensor file whose metadata holds the checksum, or its placeholder) with the
    checksum filled in: the CRC-32 of every byte with the 8 digits read as ``________``."""
    needle = f'"{CHECKSUM_KEY}":"'.encode()
    n = struct.unpack("<Q", data[:8])[0]
    at = data.index(needle, 8, 8 + n) + len(needle)
    data = data[:at] + PLACEHOLDER + data[at + 8:]
    return data[:at] + b"%08x" % zlib.crc32(data) + data[at + 8:]


def without_checksum(data):
    """`data` (a sealed tensor file) as a file from before the checksum: the key removed."""
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    del header["__metadata__"][CHECKSUM_KEY]
    return header_bytes(header) + data[8 + n:]


def read(path):
    """(tensors, sdfm metadata dict) of the file at `path`."""
    data = path.read_bytes()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    meta = json.loads(header.pop("__metadata__")["sdfm"])
    out = {}
    for name, info in header.items():
        start, end = info["data_offsets"]
        out[name] = np.frombuffer(data[8 + n + start:8 + n + end], dtype=DTYPES[info["dtype"]]).reshape(info["shape"])
    return out, meta


def is_complete(path):
    """True when `path` is a whole tensor file: the header parses and the data ends at EOF."""
    data = path.read_bytes()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    end = max(v["data_offsets"][1] for k, v in header.items() if k != "__metadata__")
    return len(data) == 8 + n + end
