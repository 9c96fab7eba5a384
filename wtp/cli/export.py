"""`wtp export DIR --format csv|ros2|ros2-yaml|krl [--out FILE]`: the replayed program out of wtp."""

from __future__ import annotations

from pathlib import Path

from wtp.errors import WtpError
from wtp.export.source import load_export_source
from wtp.files import prepare_output_file, write_bytes_atomic, write_text_atomic
from wtp.names import EXPORT_DEFAULT_NAMES, EXPORT_FORMATS


def run_export(directory: Path, fmt: str, out: Path | None = None) -> list[Path]:
    """Export DIR's replayed trajectory; returns the files written (each whole, or not at all)."""
    if fmt not in EXPORT_FORMATS:
        raise WtpError(f"unknown format {fmt!r}; choose one of {', '.join(EXPORT_FORMATS)}")
    source = load_export_source(directory)
    out = Path(out) if out is not None else Path(directory) / EXPORT_DEFAULT_NAMES[fmt]
    targets = (out.with_suffix(".src"), out.with_suffix(".dat")) if fmt == "krl" else (out,)
    for target in targets:
        _refuse_session_file(target, Path(directory))
    out = prepare_output_file(out, "--out")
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
        return _write_krl(source, out)
    except OSError as error:
        raise WtpError(f"{out}: cannot write: {error.strerror or error}") from None


def _refuse_session_file(target: Path, directory: Path) -> None:
    """A WtpError when `target` is one of the session's own files (program.json, the recordings, the report...):
    the export would replace it, and the folder would no longer replay or report."""
    from wtp.teach.outputs import PART_FILES, REPLAY_FILES, REPORT_FILES, TEACH_FILES

    own = {(directory / name).resolve() for name in TEACH_FILES + REPLAY_FILES + REPORT_FILES + PART_FILES}
    resolved = target.resolve()
    if resolved in own:
        raise WtpError(f"--out {target}: is a file of the session in {directory} ({target.name}); the export "
                       f"would replace it: name another file")


def _write_krl(source, out: Path) -> list[Path]:
    from wtp.export.krl import check_program_name, krl_files

    if out.suffix.lower() not in ("", ".src"):
        raise WtpError(f"{out}: a KRL program is NAME.src (and NAME.dat beside it); give --out NAME.src")
    src_path, dat_path = out.with_suffix(".src"), out.with_suffix(".dat")
    src, dat = krl_files(source, check_program_name(out.stem))
    if dat_path.is_dir() or src_path.is_dir():
        raise WtpError(f"{out}: a folder of that name is in the way")
    # .dat first: a .src without its .dat would not load on the controller
    write_text_atomic(dat_path, dat)
    write_text_atomic(src_path, src)
    return [src_path, dat_path]
