"""Firmware image container: round trip, corruption and version errors, C header that a C compiler accepts."""

import shutil
import struct
import subprocess

import numpy as np
import pytest

from encoder_export.errors import ImageFormatError
from encoder_export.firmware_image import (
    CONFIG_FIELDS,
    FORMAT_VERSION,
    FirmwareImage,
    decode_image,
    encode_image,
    read_image,
    write_c_header,
    write_image,
)


def _image():
    cfg = {k: i + 1 for i, k in enumerate(CONFIG_FIELDS)}
    secs = {"a.w": np.arange(-6, 6, dtype=np.int8).reshape(3, 4), "b.m": np.array([2**31 - 1, -(2**31)], np.int32),
            "c.b": np.array([-(2**40), 7], np.int64), "lut.x": np.arange(5, dtype=np.uint16),
            "s.scale": np.array([1e-7, 0.5], np.float32), "t3": np.ones((2, 3, 4), np.int16)}
    return FirmwareImage(cfg, secs)


def test_round_trip(tmp_path):
    img = _image()
    blob = write_image(tmp_path / "x.fwimg", img)
    back = read_image(tmp_path / "x.fwimg")
    assert back.config == img.config
    assert list(back.sections) == list(img.sections)
    for k, v in img.sections.items():
        assert back[k].dtype == v.dtype and back[k].shape == v.shape
        np.testing.assert_array_equal(back[k], v)
    assert blob[:8] == b"TACMFWIM" and struct.unpack_from("<I", blob, 8)[0] == FORMAT_VERSION
    assert [p.name for p in tmp_path.iterdir()] == ["x.fwimg"]        # no temp file left behind


def test_bad_crc_version_magic_truncation():
    blob = bytearray(encode_image(_image()))
    bad = bytearray(blob)
    bad[-3] ^= 0x40
    with pytest.raises(ImageFormatError, match="CRC-32 mismatch"):
        decode_image(bytes(bad), "bad.fwimg")
    v2 = bytearray(blob)
    struct.pack_into("<I", v2, 8, FORMAT_VERSION + 1)
    with pytest.raises(ImageFormatError, match="version 2"):
        decode_image(bytes(v2))
    with pytest.raises(ImageFormatError, match="magic"):
        decode_image(b"NOTANIMG" + bytes(blob[8:]))
    with pytest.raises(ImageFormatError, match="truncated"):
        decode_image(bytes(blob[:-8]))
    with pytest.raises(ImageFormatError, match="no section 'zz'"):
        decode_image(bytes(blob))["zz"]


def test_bad_section_name_and_dtype():
    img = _image()
    img.sections["bad name!"] = np.zeros(2, np.int8)
    with pytest.raises(ImageFormatError, match="section name"):
        encode_image(img)
    img = _image()
    img.sections["f64"] = np.zeros(2, np.float64)
    with pytest.raises(ImageFormatError, match="dtype"):
        encode_image(img)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed: cannot compile the generated header")
def test_c_header_compiles_and_holds_the_values(tmp_path):
    img = _image()
    write_c_header(tmp_path / "tacmamba_weights.h", img)
    src = tmp_path / "main.c"
    src.write_text('#include <stdio.h>\n#include "tacmamba_weights.h"\n'
                   'int main(void){printf("%d %d %lld %d\\n", TMW_a_w[11], TMW_b_m[1], (long long)TMW_c_b[0],'
                   ' TMW_D_MODEL); return 0;}\n')
    exe = tmp_path / "main"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-Wno-unused-const-variable", str(src), "-o", str(exe)],
                   check=True, capture_output=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    assert out == ["5", str(-(2**31)), str(-(2**40)), "1"]
