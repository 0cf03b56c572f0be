"""Reading named arrays from an untrusted ``.npz`` file without trusting its headers.

Every member's ``.npy`` header is read first (``np.lib.format.read_array_header_*``) and checked -- no
Python objects (pickle), a plain numeric dtype, a claimed size that matches the bytes the member holds and
stays under the caller's element limit -- before any array is allocated. Corrupted archives (truncated,
bit-flipped, a ``.npy`` renamed ``.npz``) become a :class:`TactileDataError` naming the file and member.
"""

from __future__ import annotations

import io
import math
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .errors import TactileDataError

NPY_MAGIC = b"\x93NUMPY"
# what decoding a damaged archive or .npy header raises; caught only around the decoding itself
_DECODE_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, struct.error, KeyError,
                  NotImplementedError, UnicodeDecodeError, OverflowError, SyntaxError, TypeError)


def _member_header(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> tuple[tuple, np.dtype, int]:
    """(shape, dtype, header bytes) of one .npy member, from its first bytes only."""
    with zf.open(info) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ValueError(f".npy format version {version} (this reader takes 1.0 and 2.0)")
        return shape, dtype, fh.tell()


def read_npz(path: str | Path, *, max_bytes: int, max_elements: int, wanted=None) -> dict[str, np.ndarray]:
    """The arrays of the NPZ `path` whose names `wanted(name)` accepts (default: all), checked before loading.

    Limits: the file at most `max_bytes`, each array at most `max_elements` elements. Raises
    :class:`TactileDataError` naming the file, the member and what was expected.
    """
    p = Path(path)
    size = p.stat().st_size
    if size > max_bytes:
        raise TactileDataError(f"{p}: file is {size} bytes, more than the limit of {max_bytes} bytes")
    with open(p, "rb") as fh:
        head = fh.read(len(NPY_MAGIC))
    if head == NPY_MAGIC:
        raise TactileDataError(f"{p}: is a single .npy array renamed .npz; expected an .npz archive of named "
                               "arrays (t_s, force_N, ...): write it with numpy.savez")
    if not zipfile.is_zipfile(p):
        raise TactileDataError(f"{p}: not an .npz archive (no zip directory found: empty, truncated or another "
                               "format)")
    out = {}
    member = "?"
    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                member = info.filename
                name = member[:-4] if member.endswith(".npy") else member
                if wanted is not None and not wanted(name):
                    continue
                out[name] = _read_member(p, zf, info, name, max_elements)
    except TactileDataError:
        raise
    except _DECODE_ERRORS as exc:
        raise TactileDataError(f"{p}: member {member!r}: corrupted .npz archive "
                               f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
    return out


def _read_member(p: Path, zf: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, max_elements: int) -> np.ndarray:
    shape, dtype, header_len = _member_header(zf, info)
    if dtype.hasobject:
        raise TactileDataError(f"{p}: {name}: holds Python objects (dtype {dtype}, loaded only with pickle); "
                               "refused: expected a numeric array")
    if dtype.kind not in "biufc" or dtype.fields is not None or dtype.subdtype is not None:
        raise TactileDataError(f"{p}: {name}: dtype {dtype} is not a real number type (expected float or integer)")
    n = math.prod(shape)
    if n > max_elements:
        raise TactileDataError(f"{p}: {name}: header claims shape {shape} ({n} elements), more than the limit "
                               f"of {max_elements} elements")
    if header_len + n * dtype.itemsize != info.file_size:
        raise TactileDataError(f"{p}: {name}: header claims shape {shape} of {dtype} ({n * dtype.itemsize} bytes) "
                               f"but the member holds {info.file_size - header_len} data bytes (corrupted file)")
    data = zf.read(info)   # checks the member's CRC-32
    return np.lib.format.read_array(io.BytesIO(data), allow_pickle=False)
