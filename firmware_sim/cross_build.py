"""Compile the generated C kernel for the host (gcc, a shared library for ctypes) and for Cortex-M targets.

The target build is bare metal: `-ffreestanding -nostdlib`, our own linker script and runtime
(c_runtime/), libgcc only for the compiler's helper routines (e.g. the 64-bit multiply ARMv6-M
lacks). No libc and no libm are linked, so a float or libm call in the tick path fails to link
instead of silently costing cycles. The flat binary starts with the entry table the emulator reads.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from .errors import FirmwareSimError, ToolchainMissing

RUNTIME_DIR = Path(__file__).resolve().parent / "c_runtime"
ARM_GCC = "arm-none-eabi-gcc"
ARM_OBJCOPY = "arm-none-eabi-objcopy"
ARM_SIZE = "arm-none-eabi-size"
APT_HINT = "apt-get install -y gcc-arm-none-eabi libnewlib-arm-none-eabi"

# -mcpu per core; the M4F/M7 builds keep the FPU enabled (as on real boards) but the kernel has no
# float code, which tests check from the instruction mix.
CPU_FLAGS = {
    "cortex-m4": ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"],
    "cortex-m7": ["-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16"],
    "cortex-m0plus": ["-mcpu=cortex-m0plus", "-mthumb", "-mfloat-abi=soft"],
}
C_FLAGS = ["-std=c99", "-O3", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-Wfloat-conversion"]


@dataclass(frozen=True)
class TargetBuild:
    """A bare-metal build: flat binary loaded at `load_address`, plus section sizes in bytes."""

    cpu: str
    binary: Path
    elf: Path
    load_address: int
    text_bytes: int
    data_bytes: int
    bss_bytes: int


def have_host_gcc() -> bool:
    """True when the host C compiler `gcc` is on PATH."""
    return shutil.which("gcc") is not None


def have_arm_gcc() -> bool:
    """True when arm-none-eabi-gcc, -objcopy and -size are on PATH."""
    return all(shutil.which(t) for t in (ARM_GCC, ARM_OBJCOPY, ARM_SIZE))


def _run(cmd: list[str], what: str) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise FirmwareSimError(f"{what} failed (exit {proc.returncode}): {' '.join(cmd)}\n{proc.stderr.strip()}")
    return proc.stdout


REFERENCE_KERNEL_FLAGS = ["-DTM_KERNEL_REFERENCE=1"]   # the plain C reference kernel (tacmamba_step.c)


def build_host_library(sources: list[Path], include_dir: Path, out: Path, reference_kernel: bool = False) -> Path:
    """gcc -shared build of the kernel sources (without the bare-metal runtime) for ctypes; reference_kernel builds
    the plain C reference kernel instead of the optimized one (the same integers)."""
    if not have_host_gcc():
        raise ToolchainMissing("host C compiler 'gcc' not found (apt-get install -y gcc)")
    out.parent.mkdir(parents=True, exist_ok=True)
    extra = REFERENCE_KERNEL_FLAGS if reference_kernel else []
    cmd = ["gcc", *C_FLAGS, *extra, "-fPIC", "-shared", f"-I{include_dir}", *map(str, sources), "-o", str(out)]
    _run(cmd, "host gcc build")
    return out


def build_target(sources: list[Path], include_dir: Path, out_dir: Path, cpu: str = "cortex-m4",
                 reference_kernel: bool = False) -> TargetBuild:
    """Bare-metal build for `cpu` (a key of CPU_FLAGS): returns the flat binary and its section sizes.
    reference_kernel: build the plain C reference kernel (no DSP instructions, no assembly) instead of the optimized
    one; both compute the same integers."""
    if cpu not in CPU_FLAGS:
        raise FirmwareSimError(f"cpu={cpu!r} is not supported; expected one of {sorted(CPU_FLAGS)}")
    if not have_arm_gcc():
        raise ToolchainMissing(f"'{ARM_GCC}' not found: the Cortex-M build needs the Arm toolchain ({APT_HINT})")
    out_dir.mkdir(parents=True, exist_ok=True)
    elf = out_dir / f"fw_{cpu}.elf"
    binary = out_dir / f"fw_{cpu}.bin"
    extra = REFERENCE_KERNEL_FLAGS if reference_kernel else []
    cmd = [ARM_GCC, *CPU_FLAGS[cpu], *C_FLAGS, *extra, "-g", "-ffreestanding", "-fno-builtin", "-nostdlib",
           "-ffunction-sections", "-fdata-sections", "-Wl,--gc-sections",
           f"-T{RUNTIME_DIR / 'cortex_m.ld'}", f"-I{include_dir}", f"-I{RUNTIME_DIR}",
           str(RUNTIME_DIR / "fw_runtime.c"), *map(str, sources), "-lgcc", "-o", str(elf)]
    _run(cmd, f"{ARM_GCC} build for {cpu}")
    _run([ARM_OBJCOPY, "-O", "binary", str(elf), str(binary)], "objcopy")
    sizes = _run([ARM_SIZE, "-A", str(elf)], "size")
    sec = {}
    for line in sizes.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[0].startswith("."):
            sec[parts[0]] = int(parts[1])
    return TargetBuild(cpu=cpu, binary=binary, elf=elf, load_address=0x08000000,
                       text_bytes=sec.get(".text", 0), data_bytes=sec.get(".data", 0),
                       bss_bytes=sec.get(".bss", 0))
