"""LZF decompression (the liblzf format PCL's ``binary_compressed`` PCD data uses), bounded
by the size the caller expects.

The stream is a sequence of tokens: a control byte below 32 starts a run of ``ctrl + 1``
literal bytes; any other starts a back-reference of ``(ctrl >> 5) + 2`` bytes (a length
field of 7 takes one more byte, added), ``((ctrl & 31) << 8) + next byte + 1`` bytes behind
the output's end; a reference may overlap the bytes it writes (a repeated pattern).

The decoder works token by token (each copy is one slice), never writes past ``size`` and
refuses a stream that would, or that reads past its end or refers before the output's start.
"""

from __future__ import annotations

#: The most output one byte of LZF data can give: a 3-byte back-reference copies 264 bytes.
MAX_RATIO = 88


class LzfError(ValueError):
    """LZF data that does not decode to the expected size; the message says why."""


def decompress(data: bytes, size: int) -> bytearray:
    """The ``size`` bytes ``data`` decodes to, or LzfError (a stream that ends early, that
    writes more than ``size`` bytes or fewer, or that refers before its start)."""
    if size > MAX_RATIO * len(data):
        raise LzfError(f"{len(data)} bytes of LZF data cannot hold {size} bytes")
    out = bytearray()
    i, o, n = 0, 0, len(data)
    while i < n:
        ctrl = data[i]
        i += 1
        if ctrl < 32:  # literal run
            end = i + ctrl + 1
            if end > n:
                raise LzfError(f"a literal run at byte {i - 1} passes the end of the data")
            if o + ctrl + 1 > size:
                raise LzfError(f"the data decodes to more than {size} bytes")
            out += data[i:end]
            o += ctrl + 1
            i = end
            continue
        length = ctrl >> 5
        if length == 7:
            if i >= n:
                raise LzfError("the data ends inside a back-reference")
            length += data[i]
            i += 1
        if i >= n:
            raise LzfError("the data ends inside a back-reference")
        distance = ((ctrl & 31) << 8) + data[i] + 1
        i += 1
        length += 2
        ref = o - distance
        if ref < 0:
            raise LzfError(f"a back-reference at output byte {o} refers {distance} bytes back, "
                           "before the start")
        if o + length > size:
            raise LzfError(f"the data decodes to more than {size} bytes")
        if distance >= length:
            out += out[ref:ref + length]
        else:  # overlapping: the last `distance` bytes repeat
            out += (out[ref:o] * (length // distance + 1))[:length]
        o += length
    if o != size:
        raise LzfError(f"the data decodes to {o} bytes, not {size}")
    return out
