"""The firmware weight image `tacmamba.fwimg`: a versioned little-endian container of named integer arrays.

Layout (all integers little-endian; see QUANTIZATION.md section 6 for the sections' meaning):

    offset  size  type      field
    0       8     char[8]   magic b"TACMFWIM"
    8       4     uint32    format version (FORMAT_VERSION = 2)
    12      4     uint32    CRC-32 (IEEE 802.3, zlib.crc32) of bytes [16, total_bytes)
    16      4     uint32    total_bytes (file size)
    20      4     uint32    n_sections
    24      4     uint32    section table offset (= HEADER_BYTES)
    28      4     uint32    n_config (number of uint32 config words, = len(CONFIG_FIELDS))
    32      4*n   uint32[]  config words, in CONFIG_FIELDS order
    ...     pad to 8
    table   48*n_sections   entries: name char[24] (ASCII, NUL padded), uint8 dtype code, uint8 ndim (0-3),
                            uint16 reserved (0), uint32 data offset, uint32 data bytes, uint32 dims[3]
                            (unused dims = 1; a scalar has ndim 0 and dims [1, 1, 1])
    data    each section's bytes, C order, every section starting at an 8-byte aligned offset

The CRC covers everything after the CRC field's own word, so a firmware can check the image in one pass
after reading the first 16 bytes. Readers must reject an unknown version rather than guess.

Why hand-written: the layout must be trivially parseable by C on an MCU (no protobuf/flatbuffers runtime),
so it is a fixed header + table; `struct` and numpy do the packing.

Two levels: `pack_container` / `unpack_container` handle the container alone (any names, any config
words); `encode_image` / `decode_image` / `read_image` / `write_image` add `image_layout.validate_image`,
the one check that the header's config and every section's dtype, shape and value ranges agree. Every
reader of an image (the kernels, the C generator, `firmware_sim run`, `--verify-image`) goes through
`decode_image`, so they accept and refuse the same files.
"""

from __future__ import annotations

import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tacbase.atomic_output import atomic_write_bytes

from .errors import ImageFormatError
from .image_layout import validate_image
from .limits import MAX_IMAGE_BYTES

MAGIC = b"TACMFWIM"
FORMAT_VERSION = 2
# Earlier versions whose arithmetic this reader does not implement: refused with a hint to re-export.
_OLD_VERSIONS = {1: "spec_version 1, one requantisation per SSM state element"}
ENTRY_BYTES = 48
NAME_BYTES = 24

# dtype codes in the section table (stable across versions: never renumber)
DTYPE_CODES = {
    1: np.dtype("<i1"), 2: np.dtype("<u1"), 3: np.dtype("<i2"), 4: np.dtype("<u2"),
    5: np.dtype("<i4"), 6: np.dtype("<u4"), 7: np.dtype("<i8"), 8: np.dtype("<f4"),
}
CODE_OF_DTYPE = {v: k for k, v in DTYPE_CODES.items()}
C_TYPES = {1: "int8_t", 2: "uint8_t", 3: "int16_t", 4: "uint16_t", 5: "int32_t", 6: "uint32_t", 7: "int64_t",
           8: "float"}

# Header config words (uint32). Order is part of the format.
CONFIG_FIELDS = (
    "d_model", "n_layers", "d_state", "d_conv", "d_inner", "dt_rank", "n_channels",
    "revin_mode",            # 0 = none, 1 = streaming
    "state_bits",            # SSM state storage width (16)
    "act_bits",              # activation width (16)
    "weight_bits",           # weight width (8)
    "input_frac_bits",       # force input is int32 Q(input_frac_bits) newtons (12)
    "z_frac_bits",           # RevIN output is int32 Q(z_frac_bits) (16)
    "delta_frac_bits",       # Delta is int32 Q(delta_frac_bits) (26)
    "spec_version",          # version of QUANTIZATION.md the arithmetic follows (2)
)
HEADER_FIXED = 32
HEADER_BYTES = (HEADER_FIXED + 4 * len(CONFIG_FIELDS) + 7) // 8 * 8
_NAME_RE = re.compile(r"^[A-Za-z0-9_.]{1,23}$")


@dataclass
class FirmwareImage:
    """config: {CONFIG_FIELDS name: int}; sections: {name: numpy array} in image order (insertion order)."""

    config: dict
    sections: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.sections[name]
        except KeyError:
            raise ImageFormatError(f"firmware image has no section {name!r}; it has {sorted(self.sections)}") from None

    def scalar(self, name: str) -> int:
        """The first element of a section as a Python int (for [1]-shaped sections such as `L0.A.shift`)."""
        return int(self[name].reshape(-1)[0])


def _align8(n: int) -> int:
    return (n + 7) // 8 * 8


def _le_dtype(arr: np.ndarray, name: str) -> np.dtype:
    dt = np.dtype(arr.dtype.str.replace("=", "<").replace("|", "<").replace(">", "<"))
    if dt not in CODE_OF_DTYPE:
        raise ImageFormatError(f"section {name!r}: dtype {arr.dtype} is not one of the image's dtypes "
                               f"{sorted(str(d) for d in CODE_OF_DTYPE)}")
    return dt


def pack_container(config: dict, sections: dict) -> bytes:
    """Serialise config words and named arrays (layout in the module docstring) without checking that they
    form a valid TacMamba image; `encode_image` is the checked writer."""
    missing = [k for k in CONFIG_FIELDS if k not in config]
    if missing:
        raise ImageFormatError(f"firmware image config lacks {missing}")
    for k in CONFIG_FIELDS:
        v = config[k]
        if not (isinstance(v, (int, np.integer)) and 0 <= int(v) < 2**32):
            raise ImageFormatError(f"firmware image config {k}={v!r} must be an integer in [0, 2^32)")
    names = list(sections)
    table_off = HEADER_BYTES
    data_off = _align8(table_off + ENTRY_BYTES * len(names))
    entries, blobs = [], []
    off = data_off
    for name in names:
        arr = np.ascontiguousarray(sections[name])
        if not _NAME_RE.match(name):
            raise ImageFormatError(f"section name {name!r} must be 1-23 characters of [A-Za-z0-9_.]")
        dt = _le_dtype(arr, name)
        if arr.ndim > 3:
            raise ImageFormatError(f"section {name!r}: {arr.ndim} dims, the image holds at most 3")
        dims = list(arr.shape) + [1] * (3 - arr.ndim) if arr.ndim else [1, 1, 1]
        raw = arr.astype(dt, copy=False).tobytes()
        entries.append(struct.pack("<24sBBHII3I", name.encode("ascii"), CODE_OF_DTYPE[dt], arr.ndim, 0, off,
                                   len(raw), *dims))
        blobs.append((off, raw))
        off = _align8(off + len(raw))
    total = off
    buf = bytearray(total)
    struct.pack_into("<8sIIIIII", buf, 0, MAGIC, FORMAT_VERSION, 0, total, len(names), table_off,
                     len(CONFIG_FIELDS))
    struct.pack_into(f"<{len(CONFIG_FIELDS)}I", buf, HEADER_FIXED, *[int(config[k]) for k in CONFIG_FIELDS])
    for i, e in enumerate(entries):
        buf[table_off + i * ENTRY_BYTES: table_off + (i + 1) * ENTRY_BYTES] = e
    for o, raw in blobs:
        buf[o: o + len(raw)] = raw
    struct.pack_into("<I", buf, 12, zlib.crc32(bytes(buf[16:])))
    return bytes(buf)


def unpack_container(blob: bytes, source: str = "<bytes>") -> FirmwareImage:
    """Parse the container (magic, version, size, CRC, table and section bounds) without the layout check.
    The arrays are read-only views into `blob`. Raises ImageFormatError naming `source`."""
    if len(blob) < HEADER_BYTES:
        raise ImageFormatError(f"{source}: {len(blob)} bytes is too short for a firmware image header "
                               f"({HEADER_BYTES} bytes)")
    magic, version, crc, total, n_sec, table_off, n_cfg = struct.unpack_from("<8sIIIIII", blob, 0)
    if magic != MAGIC:
        raise ImageFormatError(f"{source}: not a TacMamba firmware image (magic {magic!r}, expected {MAGIC!r})")
    if version in _OLD_VERSIONS:
        raise ImageFormatError(f"{source}: firmware image format version {version} ({_OLD_VERSIONS[version]}) is no "
                               f"longer supported; this reader implements version {FORMAT_VERSION} (QUANTIZATION.md "
                               "spec_version 2, factored state scale): re-export the image with "
                               "`python -m encoder_export`")
    if version != FORMAT_VERSION:
        raise ImageFormatError(f"{source}: firmware image format version {version}; this reader supports "
                               f"version {FORMAT_VERSION} only")
    if total != len(blob):
        raise ImageFormatError(f"{source}: header total_bytes = {total} but the file has {len(blob)} bytes "
                               "(truncated or extended)")
    actual = zlib.crc32(blob[16:])
    if actual != crc:
        raise ImageFormatError(f"{source}: CRC-32 mismatch (header 0x{crc:08x}, computed 0x{actual:08x}): "
                               "the image is corrupted")
    if n_cfg != len(CONFIG_FIELDS):
        raise ImageFormatError(f"{source}: header n_config = {n_cfg}, format version {FORMAT_VERSION} has "
                               f"{len(CONFIG_FIELDS)}")
    if table_off != HEADER_BYTES:
        raise ImageFormatError(f"{source}: header section table offset = {table_off}, expected {HEADER_BYTES}")
    data_start = table_off + n_sec * ENTRY_BYTES
    if data_start > total:
        raise ImageFormatError(f"{source}: header n_sections = {n_sec}: the table ({n_sec} x {ENTRY_BYTES} bytes "
                               f"at {table_off}) runs past the end of the {total}-byte file")
    config = dict(zip(CONFIG_FIELDS, struct.unpack_from(f"<{n_cfg}I", blob, HEADER_FIXED)))
    sections = {}
    for i in range(n_sec):
        raw_name, code, ndim, _, off, nbytes, d0, d1, d2 = struct.unpack_from("<24sBBHII3I", blob,
                                                                          table_off + i * ENTRY_BYTES)
        name = raw_name.rstrip(b"\0").decode("ascii", errors="replace")
        if not _NAME_RE.match(name):
            raise ImageFormatError(f"{source}: section {i} has the invalid name {name!r} (expected 1-23 "
                                   "characters of [A-Za-z0-9_.])")
        if code not in DTYPE_CODES:
            raise ImageFormatError(f"{source}: section {name!r} has dtype code {code}, expected one of "
                                   f"{sorted(DTYPE_CODES)}")
        dt = DTYPE_CODES[code]
        dims = (d0, d1, d2)
        if ndim > 3 or any(d != 1 for d in dims[ndim:]) or 0 in dims:
            raise ImageFormatError(f"{source}: section {name!r} has ndim {ndim} with dims {dims} (expected "
                                   "ndim <= 3, nonzero dims and unused dims = 1)")
        if off % 8 or off < data_start or off + nbytes > total or nbytes != d0 * d1 * d2 * dt.itemsize:
            raise ImageFormatError(f"{source}: section {name!r} has inconsistent offset/size (offset {off}, "
                                   f"{nbytes} bytes, dims {dims}, {dt}; data area [{data_start}, {total}))")
        if name in sections:
            raise ImageFormatError(f"{source}: duplicate section {name!r}")
        arr = np.frombuffer(blob, dtype=dt, count=d0 * d1 * d2, offset=off)
        sections[name] = arr.reshape(dims[:ndim])
    return FirmwareImage(config=config, sections=sections)


def encode_image(image: FirmwareImage, source: str = "<image>") -> bytes:
    """Validate (image_layout.validate_image) and serialise; an inconsistent image is never written."""
    validate_image(image, source)
    return pack_container(image.config, image.sections)


def decode_image(blob: bytes, source: str = "<bytes>") -> FirmwareImage:
    """Parse and validate: container checks, then the header/section consistency of image_layout."""
    image = unpack_container(blob, source)
    validate_image(image, source)
    return image


def write_image(path, image: FirmwareImage) -> bytes:
    """Validate, encode and write atomically (temp file + rename); returns the bytes written."""
    blob = encode_image(image, str(path))
    atomic_write_bytes(Path(path), blob)
    return blob


def read_image(path) -> FirmwareImage:
    """Read and validate a firmware image file. The size is checked against limits.MAX_IMAGE_BYTES before the
    file is read. Raises ImageFormatError (unreadable, too large, or invalid)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_IMAGE_BYTES:
            raise ImageFormatError(f"{path}: {size} bytes is above the firmware image limit of {MAX_IMAGE_BYTES} "
                                   "bytes (integer_step.limits.MAX_IMAGE_BYTES)")
        blob = path.read_bytes()
    except OSError as exc:
        raise ImageFormatError(f"cannot read firmware image {path}: {exc.strerror or exc}") from exc
    return decode_image(blob, source=str(path))


def image_crc32(blob: bytes) -> int:
    """The CRC-32 word of an encoded image's header (bytes 12-15)."""
    return struct.unpack_from("<I", blob, 12)[0]
