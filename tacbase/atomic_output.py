"""Outputs that a crash, an interrupt or a careless ``--out`` never turn into lost data.

Single files (checkpoints, recordings, ONNX, firmware images, JSON reports) are written atomically: data goes to
a temporary file in the target's own directory (same file system, so the rename is atomic), is flushed, then
``os.replace()``s the target. Outputs get ordinary 0644 permissions rather than mkstemp's 0600.

Multi-file outputs (an export, a report directory) are staged whole in a sibling directory and moved into place
only when every file is written, with a manifest (:data:`MANIFEST_NAME`) naming the command that wrote them and
each file's SHA-256. A directory is replaced only when it holds such a manifest, so ``--out`` pointed at a dataset
or a home directory is refused instead of emptied.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import ToolkitError

MANIFEST_NAME = ".tacmamba-output.json"


class OutputError(ToolkitError):
    """An output path that would destroy an input or an earlier run, or that cannot be written."""


def atomic_write_with(path, write) -> None:
    """Call write(binary file object) on a temporary file beside `path`, then rename it onto `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path, data: bytes) -> None:
    atomic_write_with(path, lambda fh: fh.write(data))


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def json_text(obj) -> str:
    """`obj` as indented JSON; NaN and infinities are refused (they are not JSON) with the key path named."""
    _reject_non_finite(obj, "$")
    return json.dumps(obj, indent=2, allow_nan=False) + "\n"


def atomic_write_json(path, obj) -> None:
    """Write `obj` as JSON atomically; refuses NaN/inf (ValueError naming the key) rather than writing non-JSON."""
    atomic_write_text(path, json_text(obj))


def _reject_non_finite(obj, where: str) -> None:
    if isinstance(obj, float) and not math.isfinite(obj):
        raise ValueError(f"{where} = {obj}: not representable in JSON (write null or a finite number)")
    if isinstance(obj, dict):
        for k, v in obj.items():
            _reject_non_finite(v, f"{where}.{k}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            _reject_non_finite(v, f"{where}[{i}]")


def refuse_output_onto_inputs(outputs: Iterable, inputs: Iterable) -> None:
    """Raise :class:`OutputError` if an output path is one of the inputs (or a directory holding one)."""
    ins = [Path(p).resolve() for p in inputs if p is not None]
    for out in outputs:
        if out is None:
            continue
        o = Path(out).resolve()
        for i in ins:
            if o == i or (o.exists() and i.exists() and os.path.samefile(o, i)):
                raise OutputError(f"output {out} is also an input of this command; choose another output path")
            if i.is_relative_to(o) and o != Path(o.anchor):
                # replacing a directory would delete the input inside it
                if o.is_dir():
                    raise OutputError(f"output directory {out} contains the input {i}; choose another output path")


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_manifest(directory, command: str, *, complete: bool = True, extra: dict | None = None) -> dict:
    """Record that `command` wrote `directory`: the file list with SHA-256 checksums and a completion flag."""
    d = Path(directory)
    files = {str(p.relative_to(d)): file_sha256(p) for p in sorted(d.rglob("*"))
             if p.is_file() and p.name != MANIFEST_NAME and not p.name.startswith(".")}
    manifest = {"command": command, "complete": bool(complete), "files": files, **(extra or {})}
    atomic_write_json(d / MANIFEST_NAME, manifest)
    return manifest


def read_manifest(directory) -> dict | None:
    """The manifest a toolkit command left in `directory`, or None when there is none (or it is unreadable)."""
    p = Path(directory) / MANIFEST_NAME
    try:
        m = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return m if isinstance(m, dict) and "command" in m else None


def verify_manifest(directory) -> list[str]:
    """Problems with `directory` against its manifest: missing, incomplete, or files whose checksum changed."""
    m = read_manifest(directory)
    if m is None:
        return [f"{directory}: no {MANIFEST_NAME} (not written by a toolkit command, or written before manifests)"]
    problems = [] if m.get("complete") else [f"{directory}: the run that wrote it did not finish"]
    for name, digest in m.get("files", {}).items():
        p = Path(directory) / name
        if not p.is_file():
            problems.append(f"{p}: listed in the manifest but missing")
        elif file_sha256(p) != digest:
            problems.append(f"{p}: changed since {m['command']} wrote it (checksum mismatch)")
    return problems


def check_writable_dir(out_dir) -> None:
    """Refuse, before any work, an output directory that cannot be written: `out_dir`, or the nearest ancestor
    that exists, must be a writable directory (a long run should not fail only when it saves its results)."""
    p = Path(out_dir).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise OutputError(f"--out {out_dir}: {p} is not a directory")
    try:  # a real probe: permission bits say nothing for root, nor for /proc or a read-only mount
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as exc:
        raise OutputError(f"--out {out_dir}: cannot write in {p} ({exc.strerror or exc})") from None


def check_output_dir(out_dir, command: str, *, overwrite: bool = False) -> None:
    """Refuse an output directory holding anything but an earlier run of `command` (that one needs `overwrite`)."""
    out = Path(out_dir)
    if not out.exists():
        return
    if not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a directory")
    if not any(out.iterdir()):
        return
    m = read_manifest(out)
    if m is None:
        raise OutputError(f"--out {out}: the directory holds files that no toolkit command wrote; "
                          "choose a new or empty directory")
    if m["command"] != command:
        raise OutputError(f"--out {out}: holds the output of {m['command']!r}, not of {command!r}; "
                          "choose another directory")
    if not overwrite:
        raise OutputError(f"--out {out}: holds an earlier {command!r} run; pass --overwrite to replace it "
                          "or choose another directory")


@contextmanager
def staged_output_dir(out_dir, command: str, *, overwrite: bool = False, inputs: Iterable = (),
                      manifest_extra: dict | None = None) -> Iterator[Path]:
    """Write a multi-file output whole or not at all.

    Yields a fresh staging directory beside `out_dir`; when the block finishes, a manifest is written into it and
    it replaces `out_dir` in two renames. On an exception or Ctrl-C the staging directory is removed and `out_dir`
    is left exactly as it was. `out_dir` must be new, empty, or an earlier output of the same `command`
    (then `overwrite` is needed); it must not be, or contain, one of `inputs`.
    """
    out = Path(out_dir)
    refuse_output_onto_inputs([out], inputs)
    check_output_dir(out, command, overwrite=overwrite)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
    except OSError as exc:
        raise OutputError(f"--out {out}: cannot create it ({exc.strerror or exc})") from None
    try:
        yield stage
        write_manifest(stage, command, extra=manifest_extra)
        os.chmod(stage, 0o755)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.replace(out, old / "previous")
            os.replace(stage, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(stage, out)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
