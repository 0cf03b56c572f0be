"""Read and write the design file: a :class:`FingertipDesign` as TOML or JSON (chosen by the file suffix).

Reading checks syntax here and everything else (sections, keys, types, ranges, design rules) in
:meth:`FingertipDesign.from_dict`, so a design file and a design built in Python are validated the same way.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, from PyPI
    import tomli as tomllib

from tacbase.atomic_output import atomic_write_text

from .errors import ConfigFileError
from .params import FingertipDesign

# a design file is a few kB; refusing anything much larger keeps a wrong path (a mesh, a log) from being parsed
MAX_DESIGN_FILE_BYTES = 1 << 20


def load_design(path: str | Path) -> FingertipDesign:
    """Read a design file (.toml or .json); sections missing from the file keep their defaults.

    Raises ConfigFileError (unreadable, too large, not UTF-8, syntax error with line, unknown section or key)
    or ParameterError (``file: section.field = value: expected ...``).
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_DESIGN_FILE_BYTES:
            raise ConfigFileError(f"{path}: {size} bytes is not a design file (limit {MAX_DESIGN_FILE_BYTES} bytes)")
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigFileError(f"{path}: cannot read config: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigFileError(f"{path}: not a UTF-8 text file (byte {exc.start}); expected TOML or JSON") from None
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigFileError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from exc
    elif path.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigFileError(f"{path}: invalid TOML: {exc}") from exc
    else:
        raise ConfigFileError(f"{path}: unknown config format {path.suffix!r}; use .toml or .json")
    return FingertipDesign.from_dict(data, origin=str(path))


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string literal is a valid TOML basic string
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def design_to_toml(design: FingertipDesign) -> str:
    """TOML text of a design. Hand-written because the stdlib reads TOML but cannot write it, and the
    structure is two levels of scalars (sections, plus the ``sources`` sub-tables)."""
    lines = []
    for section, fields in design.to_dict().items():
        lines.append(f"[{section}]")
        subs = {}
        for k, v in fields.items():
            if isinstance(v, dict):
                subs[k] = v
            else:
                lines.append(f"{k} = {_toml_value(v)}")
        for k, sub in subs.items():
            lines.append(f"\n[{section}.{k}]")
            for kk, vv in sub.items():
                lines.append(f"{json.dumps(kk)} = {_toml_value(vv)}")
        lines.append("")
    return "\n".join(lines)


def save_design(design: FingertipDesign, path: str | Path) -> None:
    """Write `design` atomically as TOML or JSON (by suffix); :func:`load_design` reads it back equal."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        atomic_write_text(path, json.dumps(design.to_dict(), indent=1) + "\n")
    elif path.suffix.lower() == ".toml":
        atomic_write_text(path, design_to_toml(design))
    else:
        raise ConfigFileError(f"{path}: unknown config format {path.suffix!r}; use .toml or .json")
