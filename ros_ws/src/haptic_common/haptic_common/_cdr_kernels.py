"""numba kernel of :mod:`haptic_common.cdr`: a leg_states / current_command JointState read in
place (the public names are in ``cdr``)."""

from __future__ import annotations

import numba
import numpy as np

from haptic_common.jit import JIT_OPTIONS

JS_OK = 0
JS_MALFORMED = 1  # truncated or not little-endian CDR: no stamp to answer
JS_BAD_LAYOUT = 2  # stamp readable, but names/lengths are not the six legs


@numba.njit(**JIT_OPTIONS)
def _u32(data, pos):
    return (data[pos] | (data[pos + 1] << 8) | (data[pos + 2] << 16)
            | (data[pos + 3] << 24))


@numba.njit(**JIT_OPTIONS)
def _doubles(data, pos, out, scratch):
    for k in range(out.shape[0]):
        for b in range(8):
            scratch[b] = data[pos + 8 * k + b]
        out[k] = scratch.view(np.float64)[0]


@numba.njit(**JIT_OPTIONS)
def _align4(pos):
    return pos + ((-(pos - 4)) % 4)


@numba.njit(**JIT_OPTIONS)
def joint_state_into(data, names, name_lengths, positions, efforts, stamp, scratch,
                     need_positions):
    """Parse a JointState (uint8 array) into ``positions``/``efforts`` (6,) and ``stamp`` (2,).

    ``names`` (6, L) uint8 and ``name_lengths`` (6,) are the expected leg names (an empty name
    list is accepted too). Without ``need_positions`` (a current command) the position
    sequence may have any length and is not read. Returns JS_OK, JS_MALFORMED or
    JS_BAD_LAYOUT.
    """
    n = data.shape[0]
    if n < 16 or data[0] != 0 or data[1] != 1:
        return JS_MALFORMED
    sec = _u32(data, 4)
    stamp[0] = sec - 4294967296 if sec >= 2147483648 else sec  # int32
    stamp[1] = _u32(data, 8)
    status = JS_OK
    pos = 12
    length = _u32(data, pos)
    pos += 4 + length
    pos = _align4(pos)
    if pos + 4 > n:
        return JS_BAD_LAYOUT
    count = _u32(data, pos)
    pos += 4
    if count != 0 and count != 6:
        status = JS_BAD_LAYOUT
    if count > 64:
        return JS_BAD_LAYOUT
    for i in range(count):
        pos = _align4(pos)
        if pos + 4 > n:
            return JS_BAD_LAYOUT
        length = _u32(data, pos)
        pos += 4
        if pos + length > n:
            return JS_BAD_LAYOUT
        if count == 6:
            if length != name_lengths[i] + 1:
                status = JS_BAD_LAYOUT
            else:
                for c in range(length - 1):
                    if data[pos + c] != names[i, c]:
                        status = JS_BAD_LAYOUT
                        break
        pos += length
    for seq in range(3):
        pos = _align4(pos)
        if pos + 4 > n:
            return JS_BAD_LAYOUT
        count = _u32(data, pos)
        pos += 4
        if count:
            pos += (-(pos - 4)) % 8
        if pos + 8 * count > n:
            return JS_BAD_LAYOUT
        if seq == 0 and need_positions or seq == 2:
            if count != 6:
                status = JS_BAD_LAYOUT
            elif seq == 0:
                _doubles(data, pos, positions, scratch)
            else:
                _doubles(data, pos, efforts, scratch)
        pos += 8 * count
    return status
