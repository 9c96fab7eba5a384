"""Output files are written whole or not at all: a NAME.part beside the target, renamed into place."""

from __future__ import annotations

import json
import os
from pathlib import Path


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write bytes to path atomically (no half-written file under the final name, ever)."""
    path = Path(path)
    part = path.with_name(path.name + ".part")
    try:
        with open(part, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str) -> None:
    """Write UTF-8 text to path atomically."""
    write_bytes_atomic(path, text.encode())


def write_json_atomic(path: Path, data: object) -> None:
    """Serialise first (strict JSON: no NaN), then write atomically."""
    write_text_atomic(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def prepare_output_file(path: Path) -> Path:
    """The path of a single output file the user named: its folder created if missing; a WtpError
    (one line) when it names a folder or cannot be created. Nothing is written beside it but NAME.part."""
    from wtp.errors import WtpError

    path = Path(path)
    if path.is_dir():
        raise WtpError(f"{path}: is a folder; name the file to write")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise WtpError(f"{path.parent}: cannot create the folder: {error.strerror or error}") from None
    return path
