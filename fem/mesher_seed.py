"""A fixed seed for fTetWild, which seeds itself from ``std::random_device`` (run in the mesher child only).

fTetWild shuffles its input faces and edge queues with a Mersenne twister seeded by ``std::random_device``
(``floatTetWild::Random``), and pytetwild exposes neither a seed nor fTetWild's ``not_sort_input``. So the same
surface and settings give a different mesh on every run (on the default body at 3 mm: 1 862 to 2 239 tets,
fingertip gain +-2 %). Measured: with ``std::random_device::_M_getval`` replaced by a fixed sequence, the first
mesh a fresh process makes is bit-identical across processes and with or without OMP threads, i.e. the device
is the only source of scatter. The mesher runs one mesh per spawned child, so one interposed function makes
every mesh of a given seed reproducible, and different seeds sample the mesher's scatter on purpose.

How: a six-line C shim defining that libstdc++ symbol is compiled with the system C compiler into the child's
scratch directory and loaded with ``RTLD_GLOBAL`` before the pytetwild extension, so the dynamic linker binds
the extension's reference to it (global scope is searched before the extension's own libstdc++). Without a C
compiler the mesh is made unseeded and :func:`seed_random_device` says so; :func:`seed_calls` tells whether
fTetWild actually drew from the shim (0 means the binding did not take and the mesh is not seeded).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from pathlib import Path

# libstdc++'s out-of-line std::random_device::_M_getval() (GLIBCXX_3.4.18): the only randomness fTetWild uses
_SHIM_C = r"""
static unsigned long long state = 0, calls = 0;
void tacmamba_set_seed(unsigned long long s) { state = s; calls = 0; }
unsigned long long tacmamba_seed_calls(void) { return calls; }
/* splitmix64: a fixed, well-mixed sequence of 32-bit draws from the seed */
unsigned int _ZNSt13random_device9_M_getvalEv(void *self) {
    unsigned long long z;
    (void)self; ++calls;
    z = (state += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return (unsigned int)(z ^ (z >> 31));
}
"""
_lib: ctypes.CDLL | None = None


def seed_random_device(seed: int, workdir: str | Path) -> tuple[bool, str]:
    """Make this process's ``std::random_device`` a fixed sequence from `seed` (call before the mesher loads).

    Returns ``(seeded, why_not)``: False with the reason when no C compiler is found or the shim does not
    build or load (the mesher then runs with its own random seeding).
    """
    global _lib
    if _lib is None:
        cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
        if cc is None:
            return False, "no C compiler (cc) to build the seed shim"
        src = Path(workdir) / "tacmamba_random_device.c"
        so = src.with_suffix(".so")
        src.write_text(_SHIM_C)
        try:
            subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", str(so), str(src)], check=True,
                           capture_output=True, timeout=60)
            _lib = ctypes.CDLL(str(so), mode=ctypes.RTLD_GLOBAL)
            _lib.tacmamba_seed_calls.restype = ctypes.c_ulonglong
        except (OSError, subprocess.SubprocessError) as exc:
            return False, f"seed shim did not build or load: {exc}"
    _lib.tacmamba_set_seed(ctypes.c_ulonglong(int(seed)))
    return True, ""


def seed_calls() -> int:
    """How many values fTetWild drew from the seeded device since the last :func:`seed_random_device`."""
    return 0 if _lib is None else int(_lib.tacmamba_seed_calls())
