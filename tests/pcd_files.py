"""PCD files as PCL writes them, for the tests: a small writer (ascii, binary and
binary_compressed with PCL's layout and page padding), LZF encoders (all literals, and a
greedy one with back-references), and liblzf's own compressor when the library is installed
(the encoder PCL's is taken from, independent of octofuse's decoder)."""

from __future__ import annotations

import ctypes
import ctypes.util

import numpy as np

PAGE = 4096


def lzf_literals(data: bytes) -> bytes:
    """Valid LZF of ``data`` made of literal runs only (control byte = run length - 1)."""
    out = bytearray()
    for i in range(0, len(data), 32):
        run = data[i:i + 32]
        out.append(len(run) - 1)
        out += run
    return bytes(out)


def lzf_compress(data: bytes) -> bytes:
    """LZF of ``data`` with back-references: greedy, the last place each 3 bytes were seen
    within 8 KiB (liblzf's scheme, without its speed)."""
    out, literal, last = bytearray(), bytearray(), {}
    i, n = 0, len(data)

    def flush():
        for k in range(0, len(literal), 32):
            out.append(len(literal[k:k + 32]) - 1)
            out.extend(literal[k:k + 32])
        literal.clear()

    while i < n:
        key = data[i:i + 3]
        j = last.get(key) if len(key) == 3 else None
        last[key] = i
        if j is None or i - j > 8192:
            literal.append(data[i])
            i += 1
            continue
        length = 3  # the match may run into the bytes it writes (an overlapping copy)
        while i + length < n and length < 264 and data[j + length] == data[i + length]:
            length += 1
        flush()
        offset, code = i - j - 1, length - 2
        if code < 7:
            out += bytes([(code << 5) | (offset >> 8), offset & 255])
        else:
            out += bytes([(7 << 5) | (offset >> 8), code - 7, offset & 255])
        i += length
    flush()
    return bytes(out)


def _liblzf():
    name = ctypes.util.find_library("lzf")
    for candidate in ([name] if name else []) + ["liblzf.so.1"]:
        try:
            return ctypes.CDLL(candidate)
        except OSError:
            pass
    return None


LIBLZF = _liblzf()


def liblzf_compress(data: bytes) -> bytes:
    """``data`` compressed by liblzf's ``lzf_compress`` (the compressor PCL's is taken from)."""
    out = ctypes.create_string_buffer(len(data) * 3 // 2 + 16)
    n = LIBLZF.lzf_compress(data, len(data), out, len(out))
    assert n > 0
    return out.raw[:n]


def liblzf_decompress(data: bytes, size: int) -> bytes:
    out = ctypes.create_string_buffer(max(size, 1))
    n = LIBLZF.lzf_decompress(data, len(data), out, size)
    assert n == size
    return out.raw[:n]


def write_pcd(path, fields, width, height=1, data="binary", viewpoint=(0, 0, 0, 1, 0, 0, 0),
              compress=lzf_literals, pad=True, header_lines=None, ascii_rgb="uint"):
    """Writes a PCD file. ``fields``: (name, TYPE, SIZE, values) with values (N,) or
    (N, COUNT) in point order (``_`` fields: padding, zeros). ``viewpoint`` None leaves the
    line out (an older header); ``header_lines`` replaces the header entirely. Binary files
    are padded with zeros as PCL's writer pads them (to a page past the data), unless
    ``pad`` is False. ``ascii_rgb``: "uint" writes rgb as PCL does (the packed integer),
    "float" as the float whose bits pack it (older writers)."""
    n = width * height
    cols = []
    for name, kind, size, values in fields:
        v = np.asarray(values)
        v = v.reshape(n, -1) if v.ndim > 1 else v.reshape(n, 1)
        cols.append((name, kind, size, np.ascontiguousarray(v.astype(
            np.dtype(f"<{ {'F': 'f', 'I': 'i', 'U': 'u'}[kind]}{size}")))))
    if data == "binary_compressed":  # PCL leaves padding fields out of compressed files
        cols = [c for c in cols if c[0] != "_"]
    if header_lines is None:
        header_lines = [
            "# .PCD v0.7 - Point Cloud Data file format", "VERSION 0.7",
            "FIELDS " + " ".join(c[0] for c in cols),
            "SIZE " + " ".join(str(c[2]) for c in cols),
            "TYPE " + " ".join(c[1] for c in cols),
            "COUNT " + " ".join(str(c[3].shape[1]) for c in cols),
            f"WIDTH {width}", f"HEIGHT {height}"]
        if viewpoint is not None:
            header_lines.append("VIEWPOINT " + " ".join(f"{v:g}" for v in viewpoint))
        header_lines += [f"POINTS {n}", f"DATA {data}"]
    head = ("\n".join(header_lines) + "\n").encode()
    if data == "ascii":
        parts = []
        for name, kind, size, v in cols:
            if name in ("rgb", "rgba"):
                packed = v.view("<u4")
                parts.append([[str(int(x)) for x in row] if ascii_rgb == "uint" else
                              [repr(float(x)) for x in row.view("<f4")] for row in packed])
            elif kind == "F":
                parts.append([["nan" if np.isnan(x) else repr(float(x)) for x in row]
                              for row in v])
            else:
                parts.append([[str(int(x)) for x in row] for row in v])
        lines = [" ".join(w for part in parts for w in part[i]) for i in range(n)]
        body = ("\n".join(lines) + "\n").encode()
    elif data == "binary":
        rows = np.empty(n, [(f"f{i}", c[3].dtype, (c[3].shape[1],)) for i, c in enumerate(cols)])
        for i, c in enumerate(cols):
            rows[f"f{i}"] = c[3]
        body = rows.tobytes()
        if pad:  # PCL stretches the file to a page past the data
            body += bytes(PAGE - len(head))
    else:
        soa = b"".join(c[3].tobytes() for c in cols)
        packed = compress(soa) if soa else b""
        body = np.array([len(packed), len(soa)], "<u4").tobytes() + packed
        if pad:  # PCL rounds the file up to whole pages
            body += bytes(-(len(head) + len(body)) % PAGE)
    with open(path, "wb") as f:
        f.write(head + body)
    return path


def pack_rgb(colors, alpha=255) -> np.ndarray:
    """(N, 3) uint8 -> packed uint32 0xAARRGGBB."""
    c = np.asarray(colors, np.uint32)
    return (np.uint32(alpha) << 24) | (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
