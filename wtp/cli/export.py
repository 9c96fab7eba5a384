"""`wtp export DIR --format csv|ros2|ros2-yaml|krl [--out FILE]`: the replayed program out of wtp."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from wtp.errors import WtpError
from wtp.export.source import load_export_source
from wtp.files import FolderLock, FolderLocked, OutputError, write_all_atomic, write_bytes_atomic, write_text_atomic
from wtp.teach.outputs import prepare_user_output_file
from wtp.names import EXPORT_DEFAULT_NAMES, EXPORT_FORMATS


def run_export(directory: Path, fmt: str, out: Path | None = None,
               warn: Callable[[str], None] = lambda line: None) -> list[Path]:
    """Export DIR's replayed trajectory; returns the files written (each whole, or not at all). DIR is locked
    meanwhile, as a replay locks it: an export read while a replay ran was written after the replay removed the
    earlier exports, the earlier trajectory's beside the new one. `warn` gets one line about what was written
    otherwise than taught (KRL labels of characters the KR C cannot show), once it is written."""
    if fmt not in EXPORT_FORMATS:
        raise WtpError(f"unknown format {fmt!r}; choose one of {', '.join(EXPORT_FORMATS)}")
    lock = _lock(Path(directory))
    try:
        return _export(directory, fmt, out, warn)
    finally:
        if lock is not None:
            lock.release()


def _lock(directory: Path) -> FolderLock | None:
    """DIR's lock, or None where DIR cannot hold one (a read-only copy of a session: nothing replays there)."""
    if not directory.is_dir():
        return None  # load_export_source says what is missing
    try:
        return FolderLock(directory, "export")
    except FolderLocked:
        raise
    except OutputError:
        return None


def _export(directory: Path, fmt: str, out: Path | None, warn: Callable[[str], None]) -> list[Path]:
    source = load_export_source(directory)
    out = Path(out) if out is not None else Path(directory) / EXPORT_DEFAULT_NAMES[fmt]
    # krl: what is written is NAME.src and NAME.dat, each checked; and --out /dev/null (a device, a pipe, a link)
    # is refused as given, not taken as the NAME of /dev/null.src
    for target in dict.fromkeys((out, out.with_suffix(".src"), out.with_suffix(".dat"))) if fmt == "krl" else (out,):
        prepare_user_output_file(target, "--out")
    try:
        if fmt == "csv":
            from wtp.export.table import csv_text
            write_text_atomic(out, csv_text(source))
            return [out]
        if fmt == "ros2":
            from wtp.export.ros2 import ros2_mcap_bytes
            write_bytes_atomic(out, ros2_mcap_bytes(source))
            return [out]
        if fmt == "ros2-yaml":
            from wtp.export.ros2 import ros2_yaml_text
            write_text_atomic(out, ros2_yaml_text(source))
            return [out]
        return _write_krl(source, out, warn)
    except OSError as error:
        raise WtpError(f"{out}: cannot write: {error.strerror or error}") from None


def _write_krl(source, out: Path, warn: Callable[[str], None]) -> list[Path]:
    from wtp.export.krl import KRL_ENCODING, changed_labels, check_program_name, krl_files

    if out.suffix.lower() not in ("", ".src"):
        raise WtpError(f"{out}: a KRL program is NAME.src (and NAME.dat beside it); give --out NAME.src")
    src_path, dat_path = out.with_suffix(".src"), out.with_suffix(".dat")
    src, dat = krl_files(source, check_program_name(out.stem))
    if dat_path.is_dir() or src_path.is_dir():
        raise WtpError(f"{out}: a folder of that name is in the way")
    # both or neither (a full disk): a .src with another program's .dat would move through other points
    write_all_atomic([(dat_path, dat.encode(KRL_ENCODING)), (src_path, src.encode(KRL_ENCODING))])
    if changed := changed_labels(source):
        more = f"; and {len(changed) - 5} more" if len(changed) > 5 else ""
        warn(f"{src_path}: {len(changed)} label{'s' if len(changed) > 1 else ''} written with ? for characters that "
             f"Windows-1252 (what a KR C reads) has not: {'; '.join(changed[:5])}{more}")
    return [src_path, dat_path]
