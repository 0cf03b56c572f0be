"""The generated integer C step compiled for the host and called through ctypes: `NativeStep`.

Integer, not float, on purpose: the integer step is the one the firmware runs and the integer ONNX graph
computes, so the native step is bit-exact with both and with the numpy kernels (`integer_step.ReferenceStep`,
which the tests compare over 2000 ticks). A float build would drift from the firmware by rounding and would need
a tolerance everywhere the host and the device are compared.

The C comes from firmware_sim.c_codegen (the image's weights as constants) plus c_runtime/host_step.c (load
the state from the caller, one fw_tick, store it back). It is built with the system `cc` (-O3, and -march=native
where the compiler can name what that means on this CPU: host_cpu_flags) at first use into a cache directory keyed
by the image's CRC-32 and the hash of the generated C, the flags and the host CPU's target options:
`$TACMAMBA_NATIVE_CACHE`, else `$XDG_CACHE_HOME/tacmamba/native_step`, else `~/.cache/tacmamba/native_step`. The
build runs in a temporary directory inside the cache and is renamed into place, so concurrent first uses never load
a half-written library.

Call shape: that of every integer_step kernel (kernel.StepKernel):

    step = NativeStep(image)
    st = step.init_state(batch)                       # integer_step.IntegerState
    feat_q, st = step.step(x_q, st)                   # x_q (batch, C) int32 Q12 N -> (batch, C*D) int16

`step` never modifies the state it is given. Without a C compiler `NativeStep` raises NativeStepUnavailable;
`load_step(image)` then prints one note and returns the numpy ReferenceStep instead.
"""

from __future__ import annotations

import ctypes
import functools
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
# input dtypes copied into the int64 input buffer as they are (every value fits int64); others (uint64, byte-swapped)
# go through the kernels' input check first
_INPUT_DTYPES = frozenset(np.dtype(t) for t in (np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint32))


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


@functools.cache
def host_cpu_flags(cc: str) -> tuple[tuple[str, ...], str]:
    """(flags, key): ("-march=native",) and the target options it resolves to on this CPU (`cc -march=native -Q
    --help=target`: the instruction sets enabled, so a cache shared by hosts with other CPUs keeps one library per
    instruction set), or ((), "portable") when the compiler cannot say (e.g. not GCC). -march=native lets GCC
    vectorise the scan with the host's vector unit (AVX2 on x86-64: about half the tick time); the integers are
    the same either way (no float in the tick)."""
    try:
        proc = subprocess.run([cc, "-march=native", "-Q", "--help=target"], capture_output=True, text=True,
                              timeout=30)
    except (OSError, subprocess.SubprocessError):
        return (), "portable"
    if proc.returncode != 0 or "-march=" not in proc.stdout:
        return (), "portable"
    return ("-march=native",), proc.stdout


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
        cpu_flags, cpu_key = host_cpu_flags(cc)
        h.update(" ".join([*C_FLAGS, *cpu_flags]).encode())
        h.update(cpu_key.encode())
        final = root / f"{crc:08x}-{h.hexdigest()[:16]}" / LIB_NAME
        if final.exists():
            return final
        lib = tmp / LIB_NAME
        cmd = [cc, *C_FLAGS, *cpu_flags, "-fPIC", "-shared", f"-I{gen.out_dir}", str(gen.out_dir / HOST_SOURCE.name),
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


class _Layout:
    """The state block of `rows` rows (host_step.c's layout, each part 8-byte aligned) and the kernel's per-size
    buffers: the int64 input the C reads and the int16 feature it writes (both reused: the feature is copied out)."""

    def __init__(self, kernel: NativeStep, rows: int):
        def a8(n):
            return (n + 7) & ~7
        L, E, K, N = kernel.n_layers, kernel.E, kernel.K, kernel.N
        sd = np.dtype(kernel.state_dtype).newbyteorder("<")
        off_conv = a8(rows * 32)
        off_ssm = off_conv + a8(L * rows * E * (K - 1) * 2)
        self.rows, self.batch = rows, rows // kernel.C
        self.dtype = np.dtype({"names": ["revin", "conv", "ssm"],
                               "formats": [("<i8", (rows, 4)), ("<i2", (L, rows, E, K - 1)), (sd, (L, rows, E, N))],
                               "offsets": [0, off_conv, off_ssm],
                               "itemsize": off_ssm + a8(L * rows * E * N * sd.itemsize)})
        self.block_type = ctypes.c_char * self.dtype.itemsize
        self.x_c = (ctypes.c_int64 * rows)()
        self.x = np.frombuffer(self.x_c, np.int64).reshape(self.batch, kernel.C)
        self.x_addr = ctypes.addressof(self.x_c)
        self.feat_c = (ctypes.c_int16 * (self.batch * kernel.n_out))()
        self.feat = np.frombuffer(self.feat_c, np.int16).reshape(self.batch, kernel.n_out)
        self.feat_addr = ctypes.addressof(self.feat_c)


def _view_field(i: int, doc: str) -> property:
    """Field i of a _BlockState (0 revin, 1 conv, 2 ssm): read builds the block's views once; assigning replaces
    the field (and so detaches the state from its block)."""
    return property(lambda st: st._fields()[i], lambda st, value: st._fields().__setitem__(i, value), doc=doc)


class _BlockState(IntegerState):
    """An IntegerState held as one state block (a ctypes byte array in _Layout's layout) that NativeStep.step passes
    to the C as one pointer. revin, conv and ssm are numpy views of the block, built at first access, so a state
    that only goes back into step costs no views. Writing into the views writes the block; assigning new arrays
    (state.revin = a, state.conv[0] = a) detaches the state from its block, and step then packs it like any other
    IntegerState. copy(), pickle and copy.deepcopy give a plain IntegerState."""

    _views = _orig = None                       # set at first access (_fields)

    def __init__(self, layout: _Layout, block):
        self._layout, self._block, self._addr = layout, block, ctypes.addressof(block)

    def _fields(self) -> list:
        if self._views is None:
            blk = np.ndarray((), self._layout.dtype, self._block)
            conv, ssm = list(blk["conv"]), list(blk["ssm"])
            self._views = [blk["revin"], conv, ssm]
            self._orig = (self._views[0], tuple(conv), tuple(ssm))
        return self._views

    def _in_block(self) -> bool:
        """True when every array of the state is still the block's own view (none assigned since)."""
        v, o = self._views, self._orig
        if v is None:
            return True
        return v[0] is o[0] and len(v[1]) == len(o[1]) and len(v[2]) == len(o[2]) \
            and all(a is b for a, b in zip(v[1], o[1])) and all(a is b for a, b in zip(v[2], o[2]))

    revin = _view_field(0, "(rows, 4) int64 RevIN moments, a view of the block")
    conv = _view_field(1, "n_layers x (rows, E, K-1) int16 views of the block")
    ssm = _view_field(2, "n_layers x (rows, E, N) state views of the block")

    def __reduce__(self):
        return IntegerState, (self.revin, list(self.conv), list(self.ssm))


class NativeStep(StepKernel):
    """The generated integer C step of `image` on the host (API: integer_step.kernel.StepKernel).

    The states it returns hold their arrays in one byte block (host_step.c's layout, _BlockState), so a call on
    one of them is one allocation, one C call and one copy of the feature; any other IntegerState of the right
    shapes (e.g. ReferenceStep.init_state) is packed into a block first. One instance serves one thread at a time
    (its input and feature buffers are reused by every call); separate instances may run in separate threads."""

    name = "native integer C (host cc)"

    def __init__(self, image: FirmwareImage):
        super().__init__(image)
        cc = host_compiler()
        if cc is None:
            raise NativeStepUnavailable("no C compiler ('cc') on PATH: the native step cannot be built "
                                        "(apt-get install -y gcc); the numpy ReferenceStep computes the same integers")
        self.library = _build(image, cc)
        # PyDLL keeps the GIL through the call: the tick's working state is the library's statics, shared by every
        # NativeStep of the image in the process, so two threads must not run it at once (and a ~10 us call gains
        # nothing from releasing the GIL)
        lib = ctypes.PyDLL(str(self.library))
        fn = lib.tm_host_step
        fn.restype = ctypes.c_int64
        fn.argtypes = [ctypes.c_int32, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._lib, self._fn = lib, fn
        self._layouts: dict[int, _Layout] = {}

    def _layout(self, rows: int) -> _Layout:
        lay = self._layouts.get(rows)
        if lay is None:
            lay = self._layouts[rows] = _Layout(self, rows)
        return lay

    def init_state(self, batch: int = 1) -> IntegerState:
        """All-zero state for `batch` streams, as a state block (the fast input of `step`)."""
        lay = self._layout(int(batch) * self.C)
        return _BlockState(lay, lay.block_type())

    def _pack(self, state: IntegerState, lay: _Layout) -> _BlockState:
        """`state` copied into a new state block (after checking its shapes against the image)."""
        rows = lay.rows
        shapes = (rows, self.E, self.K - 1), (rows, self.E, self.N)
        if np.shape(state.revin) != (rows, 4) or len(state.conv) != self.n_layers or len(state.ssm) != self.n_layers \
                or any(np.shape(c) != shapes[0] for c in state.conv) \
                or any(np.shape(s) != shapes[1] for s in state.ssm):
            raise KernelInputError(f"{type(self).__name__}.step: state does not match the image (revin ({rows}, 4), "
                                   f"{self.n_layers} layers of conv {shapes[0]} and ssm {shapes[1]})")
        packed = _BlockState(lay, lay.block_type())
        packed.revin[:] = state.revin
        for dst, src in zip(packed.conv + packed.ssm, list(state.conv) + list(state.ssm)):
            dst[:] = src
        return packed

    def step(self, x_q, state: IntegerState) -> tuple[np.ndarray, IntegerState]:
        """x_q (batch, C) int32 Q12 force -> (feature int16 (batch, C*D), new state). `state` is not modified."""
        x = x_q if type(x_q) is np.ndarray else np.asarray(x_q)
        shape = x.shape
        if x.dtype not in _INPUT_DTYPES or len(shape) != 2 or shape[1] != self.C:
            x = self._check_input(x_q, state)      # raises the kernels' KernelInputError, else int64
            shape = x.shape
        rows = shape[0] * self.C
        lay = self._layouts.get(rows) or self._layout(rows)
        if type(state) is _BlockState and state._layout is lay and state._in_block():
            src = state
        else:
            if np.shape(state.revin)[:1] != (rows,):
                self._check_input(x_q, state)      # the kernels' rows message
            src = self._pack(state, lay)
        if rows == 1:
            lay.x_c[0] = x.item()
        else:
            lay.x[...] = x
        new = _BlockState(lay, lay.block_type())
        bad = self._fn(shape[0], lay.x_addr, src._addr, new._addr, lay.feat_addr)
        if bad:
            self._check_input(x_q, state)
            raise KernelInputError(f"{type(self).__name__}.step: Q12 input {int(lay.x.reshape(-1)[bad - 1])} outside "
                                   "the 21-bit range [-2^20, 2^20 - 1]")
        return lay.feat.copy(), new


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
