"""Firmware image: the container (round trip, corruption, version), the one validation layer (header config vs
sections), a fuzzed reader (hypothesis: every malformed image is an ImageFormatError, none is accepted), and the
C header that a C compiler accepts."""

import shutil
import struct
import subprocess
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from integer_step import FirmwareImage, ImageFormatError, decode_image, encode_image, read_image, write_image
from integer_step.image_format import (
    CONFIG_FIELDS,
    FORMAT_VERSION,
    HEADER_BYTES,
    HEADER_FIXED,
    image_crc32,
    pack_container,
    unpack_container,
)


def _container():
    cfg = {k: i + 1 for i, k in enumerate(CONFIG_FIELDS)}
    secs = {"a.w": np.arange(-6, 6, dtype=np.int8).reshape(3, 4), "b.m": np.array([2**31 - 1, -(2**31)], np.int32),
            "c.b": np.array([-(2**40), 7], np.int64), "lut.x": np.arange(5, dtype=np.uint16),
            "s.scale": np.array([1e-7, 0.5], np.float32), "t3": np.ones((2, 3, 4), np.int16)}
    return cfg, secs


def _recrc(buf: bytearray) -> bytes:
    """Make the CRC valid again after an edit: what a hostile (not a corrupted) file looks like."""
    struct.pack_into("<I", buf, 12, zlib.crc32(bytes(buf[16:])))
    return bytes(buf)


def test_container_round_trip():
    cfg, secs = _container()
    back = unpack_container(pack_container(cfg, secs))
    assert back.config == cfg and list(back.sections) == list(secs)
    for k, v in secs.items():
        assert back[k].dtype == v.dtype and back[k].shape == v.shape
        np.testing.assert_array_equal(back[k], v)


def test_image_round_trip(tiny_image, tmp_path):
    blob = write_image(tmp_path / "x.fwimg", tiny_image)
    back = read_image(tmp_path / "x.fwimg")
    assert back.config == tiny_image.config and list(back.sections) == list(tiny_image.sections)
    for k, v in tiny_image.sections.items():
        np.testing.assert_array_equal(back[k], v)
    assert blob[:8] == b"TACMFWIM" and struct.unpack_from("<I", blob, 8)[0] == FORMAT_VERSION
    assert [p.name for p in tmp_path.iterdir()] == ["x.fwimg"]        # no temp file left behind


def test_bad_crc_version_magic_truncation(tiny_image):
    blob = bytearray(encode_image(tiny_image))
    bad = bytearray(blob)
    bad[-3] ^= 0x40
    with pytest.raises(ImageFormatError, match="bad.fwimg: CRC-32 mismatch"):
        decode_image(bytes(bad), "bad.fwimg")
    v2 = bytearray(blob)
    struct.pack_into("<I", v2, 8, FORMAT_VERSION + 1)
    with pytest.raises(ImageFormatError, match=f"version {FORMAT_VERSION + 1}; this reader supports"):
        decode_image(bytes(v2))
    with pytest.raises(ImageFormatError, match="magic"):
        decode_image(b"NOTANIMG" + bytes(blob[8:]))
    with pytest.raises(ImageFormatError, match="truncated"):
        decode_image(bytes(blob[:-8]))
    with pytest.raises(ImageFormatError, match="no section 'zz'"):
        decode_image(bytes(blob))["zz"]


def test_a_version_1_image_is_refused_with_a_re_export_hint(tiny_image):
    old = bytearray(encode_image(tiny_image))
    struct.pack_into("<I", old, 8, 1)
    struct.pack_into("<I", old, 12, zlib.crc32(bytes(old[16:])))
    with pytest.raises(ImageFormatError, match=r"old.fwimg: firmware image format version 1 \(spec_version 1, one "
                       r"requantisation per SSM state element\) is no longer supported.*re-export"):
        decode_image(bytes(old), "old.fwimg")


def test_bad_section_name_and_dtype():
    cfg, secs = _container()
    with pytest.raises(ImageFormatError, match="section name"):
        pack_container(cfg, {**secs, "bad name!": np.zeros(2, np.int8)})
    with pytest.raises(ImageFormatError, match="dtype"):
        pack_container(cfg, {**secs, "f64": np.zeros(2, np.float64)})


def _with_config(image, **words):
    return pack_container({**image.config, **words}, image.sections)


@pytest.mark.parametrize("words, needle", [
    ({"d_model": 32}, r"'embed.w' has shape \[1, 8\], the header config .* implies \[1, 32\]"),
    ({"n_channels": 2}, r"'embed.w' has shape \[1, 8\]"),
    ({"n_layers": 2}, "lacks section"),
    ({"d_state": 8}, "'L0.x_proj.w' has shape"),
    ({"state_bits": 8}, "state_bits = 8"),
    ({"spec_version": 1}, "spec_version = 1, this reader implements spec_version = 2"),
    ({"d_model": 100000}, r"d_model = 100000, expected 1 <= d_model <= 1023"),
    ({"d_conv": 1}, "d_conv = 1"),
])
def test_a_header_that_disagrees_with_its_sections_is_refused(tiny_image, words, needle):
    with pytest.raises(ImageFormatError, match=needle):
        decode_image(_with_config(tiny_image, **words), "edited.fwimg")


@pytest.mark.parametrize("edit, needle", [
    (lambda s: s.__setitem__("L0.in_proj.s", np.full_like(s["L0.in_proj.s"], 70)), "requantisation shift"),
    # the per-element output requantisation of spec_version 1
    (lambda s: s.__setitem__("L0.y.m", np.repeat(s["L0.y.m"][:, None], 4, axis=1)), "'L0.y.m' has shape"),
    (lambda s: s.__setitem__("L0.ssm.bm", np.zeros((16, 4), np.int32)), "unexpected section"),
    (lambda s: s.__setitem__("L0.conv.w", s["L0.conv.w"].astype(np.int16)), "dtype int16, expected int8"),
    (lambda s: s.__setitem__("lut.exp2", s["lut.exp2"][::-1].copy()), "differs from the spec's table"),
    (lambda s: s.__setitem__("meta.json", np.frombuffer(b"[1]", np.uint8).copy()), "expected an object"),
    (lambda s: s.__setitem__("extra", np.zeros(1, np.int8)), "unexpected section"),
])
def test_a_section_the_kernels_cannot_run_is_refused(tiny_image, edit, needle):
    secs = dict(tiny_image.sections)
    edit(secs)
    blob = pack_container(tiny_image.config, secs)
    with pytest.raises(ImageFormatError, match=needle):
        decode_image(blob, "edited.fwimg")
    with pytest.raises(ImageFormatError, match=needle):
        encode_image(FirmwareImage(tiny_image.config, secs))           # nor is one ever written


@pytest.fixture(scope="module")
def tiny_blob(tiny_image):
    return encode_image(tiny_image)


def _decode_or_format_error(blob: bytes):
    """The reader's contract: an image that decodes, or an ImageFormatError naming the source; nothing else."""
    try:
        return decode_image(blob, "fuzz.fwimg")
    except ImageFormatError as exc:
        assert "fuzz.fwimg" in str(exc)
        return None


FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(cut=st.integers(min_value=0, max_value=11135))
def test_fuzz_truncation(tiny_blob, cut):
    cut %= len(tiny_blob)                 # every strict prefix of the image
    assert _decode_or_format_error(tiny_blob[:cut]) is None


@FUZZ
@given(pos=st.integers(min_value=0, max_value=11135), bit=st.integers(min_value=0, max_value=7),
       fix_crc=st.booleans())
def test_fuzz_bit_flips(tiny_blob, tiny_image, pos, bit, fix_crc):
    buf = bytearray(tiny_blob)
    pos %= len(buf)
    buf[pos] ^= 1 << bit
    blob = _recrc(buf) if fix_crc and pos >= 16 else bytes(buf)
    img = _decode_or_format_error(blob)
    if img is not None:
        # accepted only if it is still a consistent image (a flipped weight or scale stays an image): the
        # header and every section shape still agree, so every kernel can run it
        assert fix_crc and img.config == tiny_image.config
        assert {k: v.shape for k, v in img.sections.items() if k != "meta.json"} == \
               {k: np.asarray(v).shape for k, v in tiny_image.sections.items() if k != "meta.json"}


@FUZZ
@given(word=st.integers(min_value=0, max_value=(HEADER_BYTES - 16) // 4 - 1), value=st.integers(0, 2**32 - 1))
def test_fuzz_header_words(tiny_blob, tiny_image, word, value):
    buf = bytearray(tiny_blob)
    struct.pack_into("<I", buf, 16 + 4 * word, value)
    img = _decode_or_format_error(_recrc(buf))
    if img is not None:
        assert img.config == tiny_image.config          # only a no-op edit is accepted


def test_huge_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    import integer_step.image_format as fmt

    p = tmp_path / "big.fwimg"
    p.write_bytes(b"\0" * 4096)
    monkeypatch.setattr(fmt, "MAX_IMAGE_BYTES", 1024)
    with pytest.raises(ImageFormatError, match="above the firmware image limit"):
        read_image(p)


def test_header_constants():
    assert HEADER_BYTES == 96 and HEADER_FIXED == 32


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed: cannot compile the generated header")
def test_c_header_compiles_and_holds_the_values(tiny_image, tmp_path):
    from encoder_export.c_header import write_c_header

    blob = encode_image(tiny_image)
    write_c_header(tmp_path / "tacmamba_weights.h", tiny_image, blob)
    src = tmp_path / "main.c"
    src.write_text('#include <stdio.h>\n#include "tacmamba_weights.h"\n'
                   'int main(void){printf("%d %d %lld %d %u\\n", TMW_L0_in_proj_w[5], TMW_embed_s[0],'
                   ' (long long)TMW_revin_params[0], TMW_D_MODEL, TMW_IMAGE_CRC32); return 0;}\n')
    exe = tmp_path / "main"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-Wno-unused-const-variable", str(src), "-o", str(exe)],
                   check=True, capture_output=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    assert out == [str(int(tiny_image["L0.in_proj.w"].reshape(-1)[5])), str(int(tiny_image["embed.s"][0, 0])),
                   str(int(tiny_image["revin.params"][0])), "8", str(image_crc32(blob))]
