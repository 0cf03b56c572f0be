"""The generated integer C step compiled for the host and called through ctypes: `NativeStep`.

Integer, not float, on purpose: the integer step is the one the firmware runs and the integer ONNX graph
computes, so the native step is bit-exact with both and with the numpy kernels (`integer_step.ReferenceStep`,
which the tests compare over 2000 ticks). A float build would drift from the firmware by rounding and would need
a tolerance everywhere the host and the device are compared.

The C comes from firmware_sim.c_codegen (the image's weights as constants) plus c_runtime/host_step.c (load
the state from the caller, one fw_tick, store it back). It is built with the system `cc` at first use into a
cache directory keyed by the image's CRC-32 and the hash of the generated C: `$TACMAMBA_NATIVE_CACHE`, else
`$XDG_CACHE_HOME/tacmamba/native_step`, else `~/.cache/tacmamba/native_step`. The build runs in a temporary
directory inside the cache and is renamed into place, so concurrent first uses never load a half-written library.

Call shape: that of every integer_step kernel (kernel.StepKernel):

    step = NativeStep(image)
    st = step.init_state(batch)                       # integer_step.IntegerState
    feat_q, st = step.step(x_q, st)                   # x_q (batch, C) int32 Q12 N -> (batch, C*D) int16

`step` never modifies the state it is given. Without a C compiler `NativeStep` raises NativeStepUnavailable;
`load_step(image)` then prints one note and returns the numpy ReferenceStep instead.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from integer_step import IntegerState, KernelInputError, ReferenceStep, StepKernel
from integer_step.image_format import FirmwareImage, encode_image, image_crc32

from .c_codegen import RUNTIME_DIR, generate
from .cross_build import C_FLAGS
from .errors import ToolchainMissing

HOST_SOURCE = RUNTIME_DIR / "host_step.c"
CACHE_ENV = "TACMAMBA_NATIVE_CACHE"
LIB_NAME = "libtacmamba_native_step.so"


class NativeStepUnavailable(ToolchainMissing):
    """The native step cannot be built here: no C compiler (`cc`) on PATH, a compile error, or no writable cache."""


def host_compiler() -> str | None:
    """Path of the system C compiler `cc` (else `gcc`), None when there is none."""
    return shutil.which("cc") or shutil.which("gcc")


def cache_root() -> Path:
    """The directory that holds the built native steps (see the module docstring)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tacmamba" / "native_step"


def _build(image: FirmwareImage, cc: str) -> Path:
    """The cached library of `image`, building it first if needed (atomic: temp dir + rename)."""
    crc = image_crc32(encode_image(image, "firmware image"))
    root = cache_root()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NativeStepUnavailable(f"cannot create the native step cache {root} ({exc.strerror}); set "
                                    f"{CACHE_ENV} to a writable directory") from exc
    with tempfile.TemporaryDirectory(prefix=".build-", dir=root) as tmp:
        tmp = Path(tmp)
        gen = generate(image, tmp / "src")
        shutil.copyfile(HOST_SOURCE, tmp / "src" / HOST_SOURCE.name)
        h = hashlib.sha256()
        for name in ("fw_kernel.h", "fw_model_data.h", "tacmamba_step.c", HOST_SOURCE.name):
            h.update((gen.out_dir / name).read_bytes())
        h.update(" ".join(C_FLAGS).encode())
        final = root / f"{crc:08x}-{h.hexdigest()[:16]}" / LIB_NAME
        if final.exists():
            return final
        lib = tmp / LIB_NAME
        cmd = [cc, *C_FLAGS, "-fPIC", "-shared", f"-I{gen.out_dir}", str(gen.out_dir / HOST_SOURCE.name),
               "-o", str(lib)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            first = " | ".join(proc.stderr.strip().splitlines()[:3])
            raise NativeStepUnavailable(f"the native step did not compile with {cc} (exit {proc.returncode}): {first}")
        final.parent.mkdir(parents=True, exist_ok=True)
        staged = final.parent / f".{LIB_NAME}.{os.getpid()}.tmp"
        shutil.copyfile(lib, staged)
        os.replace(staged, final)
        return final


class NativeStep(StepKernel):
    """The generated integer C step of `image` on the host (API: integer_step.kernel.StepKernel).

    The states it returns are views of one byte block per call (host_step.c's layout), so the next call passes
    one pointer; any other IntegerState of the right shapes (e.g. ReferenceStep.init_state) is packed first."""

    name = "native integer C (host cc)"

    def __init__(self, image: FirmwareImage):
        super().__init__(image)
        cc = host_compiler()
        if cc is None:
            raise NativeStepUnavailable("no C compiler ('cc') on PATH: the native step cannot be built "
                                        "(apt-get install -y gcc); the numpy ReferenceStep computes the same integers")
        self.library = _build(image, cc)
        lib = ctypes.CDLL(str(self.library))
        fn = lib.tm_host_step
        fn.restype = ctypes.c_int64
        fn.argtypes = [ctypes.c_int32, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._lib, self._fn = lib, fn
        self._x = np.zeros(64, np.int64)             # input buffer, grown on demand
        self._x_addr = self._x.ctypes.data
        self._last = None                            # (block address, revin, conv views, ssm views) of the last result
        self._dtypes: dict[int, np.dtype] = {}

    def _block_dtype(self, rows: int) -> np.dtype:
        """The state block of `rows` rows as one structured dtype (host_step.c's layout; each part 8-byte aligned):
        fields revin (rows, 4) int64, conv (L, rows, E, K-1) int16, ssm (L, rows, E, N), feat (batch, C*D) int16.
        Cached per size: a block is then one allocation and four field views."""
        dt = self._dtypes.get(rows)
        if dt is None:
            def a8(n):
                return (n + 7) & ~7
            L, E, K, N = self.n_layers, self.E, self.K, self.N
            sd = np.dtype(self.state_dtype)
            off_conv = a8(rows * 32)
            off_ssm = off_conv + a8(L * rows * E * (K - 1) * 2)
            off_out = off_ssm + a8(L * rows * E * N * sd.itemsize)
            dt = np.dtype({"names": ["revin", "conv", "ssm", "feat"],
                           "formats": [("<i8", (rows, 4)), ("<i2", (L, rows, E, K - 1)), (sd.newbyteorder("<"),
                                                                                          (L, rows, E, N)),
                                       ("<i2", (rows // self.C, self.n_out))],
                           "offsets": [0, off_conv, off_ssm, off_out],
                           "itemsize": off_out + a8(rows // self.C * self.n_out * 2)})
            self._dtypes[rows] = dt
        return dt

    def _block(self, rows: int, zero: bool = False):
        """A new state block: (block, address, IntegerState of views, feature view)."""
        blk = (np.zeros if zero else np.empty)((), self._block_dtype(rows))
        conv, ssm = blk["conv"], blk["ssm"]
        st = IntegerState(blk["revin"], list(conv), list(ssm))
        return blk, blk.ctypes.data, st, blk["feat"]

    def init_state(self, batch: int = 1) -> IntegerState:
        """All-zero state for `batch` streams, as a state block (the fast input of `step`)."""
        blk, addr, st, _ = self._block(int(batch) * self.C, zero=True)
        self._last = (addr, st.revin, tuple(st.conv), tuple(st.ssm))
        return st

    def _address_of(self, state: IntegerState, rows: int) -> int:
        """Address of a state block holding `state`: the block of the last result when `state` is it (identity of
        every array), else a new block the state is copied into."""
        last = self._last
        if last is not None and state.revin is last[1] and len(state.conv) == len(last[2]) \
                and all(a is b for a, b in zip(state.conv, last[2])) \
                and all(a is b for a, b in zip(state.ssm, last[3])):
            return last[0]
        blk, addr, st, _ = self._block(rows)
        shapes = (rows, self.E, self.K - 1), (rows, self.E, self.N)
        if len(state.conv) != self.n_layers or len(state.ssm) != self.n_layers \
                or any(np.shape(c) != shapes[0] for c in state.conv) \
                or any(np.shape(s) != shapes[1] for s in state.ssm):
            raise KernelInputError(f"{type(self).__name__}.step: state does not match the image ({self.n_layers} "
                                   f"layers of conv {shapes[0]} and ssm {shapes[1]})")
        st.revin[:] = state.revin
        for dst, src in zip(st.conv + st.ssm, list(state.conv) + list(state.ssm)):
            dst[:] = src
        self._keep = blk                           # alive until the call returns
        return addr

    def step(self, x_q, state: IntegerState) -> tuple[np.ndarray, IntegerState]:
        """x_q (batch, C) int32 Q12 force -> (feature int16 (batch, C*D), new state). `state` is not modified."""
        x = np.asarray(x_q)
        if x.ndim != 2 or x.shape[1] != self.C or x.dtype.kind not in "iu" or x.dtype == np.uint64 \
                or state.revin.shape != (x.shape[0] * self.C, 4):
            x = self._check_input(x_q, state)      # raises the kernels' KernelInputError (or: uint64 that fits)
        rows = x.shape[0] * self.C
        if rows > self._x.size:
            self._x = np.zeros(rows, np.int64)
            self._x_addr = self._x.ctypes.data
        self._x[:rows] = x.reshape(-1)
        src = self._address_of(state, rows)
        blk, addr, new, feat = self._block(rows)
        bad = self._fn(x.shape[0], self._x_addr, src, addr)
        self._keep = None
        if bad:
            self._check_input(x_q, state)
            raise KernelInputError(f"{type(self).__name__}.step: Q12 input {int(x.reshape(-1)[bad - 1])} outside "
                                   "the 21-bit range [-2^20, 2^20 - 1]")
        self._last = (addr, new.revin, tuple(new.conv), tuple(new.ssm))
        return feat, new


def load_step(image: FirmwareImage, native: bool | None = None, quiet: bool = False) -> StepKernel:
    """The fastest integer step for `image`: NativeStep when a C compiler exists, else (one note on stderr) the
    numpy ReferenceStep. native=True insists (NativeStepUnavailable without a compiler); native=False is numpy."""
    if native is False:
        return ReferenceStep(image)
    try:
        return NativeStep(image)
    except NativeStepUnavailable as exc:
        if native:
            raise
        if not quiet:
            print(f"note: {exc}; using the numpy integer step", file=sys.stderr)
        return ReferenceStep(image)
