"""PNG writing with the standard library only (zlib + struct): no Pillow needed."""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np

from .errors import Error


def check_writable(path) -> str:
    """Raises Error unless a file can be created at ``path``; returns the path as a str.

    Called before long work (renders, animations) so a bad output path fails at once.
    """
    path = os.fspath(path)
    if not path:
        raise Error("output path is empty")
    if os.path.isdir(path):
        raise Error(f"{path}: is a directory, not a file path")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise Error(f"{path}: cannot write, directory {parent} does not exist")
    if not os.access(parent, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise Error(f"{path}: cannot write, permission denied")
    return path


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png(image) -> bytes:
    """PNG bytes of an (H, W, 3) or (H, W, 4) uint8 RGB(A) image, or an (H, W) grey image."""
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise Error(f"write_png needs a uint8 image, got {a.dtype}")
    if a.ndim == 2:
        color_type, channels = 0, 1
        a = a[:, :, None]
    elif a.ndim == 3 and a.shape[2] in (1, 3, 4):
        channels = a.shape[2]
        color_type = {1: 0, 3: 2, 4: 6}[channels]
    else:
        raise Error(f"write_png needs an (H, W), (H, W, 3) or (H, W, 4) image, got shape {a.shape}")
    h, w = a.shape[:2]
    if h == 0 or w == 0:
        raise Error(f"write_png: image has no pixels (shape {a.shape})")
    raw = np.empty((h, 1 + w * channels), np.uint8)
    raw[:, 0] = 0  # filter type 0 (None) per scanline
    raw[:, 1:] = np.ascontiguousarray(a).reshape(h, w * channels)
    header = struct.pack(">IIBBBBB", w, h, 8, color_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
            + _chunk(b"IEND", b""))


def write_png(path, image) -> str:
    """Writes an (H, W, 3) uint8 image (rows top to bottom) as PNG; returns the path.

    Raises boundtree.Error for a path that cannot be written or an image of the wrong type.
    """
    path = check_writable(path)
    data = encode_png(image)
    try:
        with open(path, "wb") as f:
            f.write(data)
    except OSError as e:
        raise Error(f"{path}: cannot write ({e.strerror or e})") from None
    return path


def read_png(path) -> np.ndarray:
    """Reads back the 8-bit, non-interlaced PNGs that write_png makes (for tests and tools)."""
    with open(os.fspath(path), "rb") as f:
        data = f.read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise Error(f"{path}: not a PNG file")
    pos, idat, w = 8, b"", None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        (crc,) = struct.unpack(">I", data[pos + 8 + n:pos + 12 + n])
        if zlib.crc32(kind + body) & 0xFFFFFFFF != crc:
            raise Error(f"{path}: bad CRC in chunk {kind!r}")
        if kind == b"IHDR":
            w, h, depth, color_type, _, _, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 8 or interlace != 0:
                raise Error(f"{path}: only 8-bit non-interlaced PNGs are supported")
            channels = {0: 1, 2: 3, 6: 4}[color_type]
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
        pos += 12 + n
    if w is None:
        raise Error(f"{path}: no IHDR chunk")
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + w * channels)
    stride = w * channels
    out = np.zeros((h, stride), np.int32)
    for y in range(h):  # undo the per-row filters (0..4)
        f, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        prev = out[y - 1] if y else np.zeros(stride, np.int32)
        if f == 0:
            out[y] = line
        elif f == 2:
            out[y] = (line + prev) & 255
        else:
            row = np.zeros(stride, np.int32)
            for x in range(stride):
                a = row[x - channels] if x >= channels else 0
                b = prev[x]
                c = prev[x - channels] if x >= channels else 0
                if f == 1:
                    p = a
                elif f == 3:
                    p = (a + b) // 2
                else:
                    pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                    p = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                row[x] = (line[x] + p) & 255
            out[y] = row
    img = out.astype(np.uint8).reshape(h, w, channels)
    return img[:, :, 0] if channels == 1 else img
