"""The files of one taught session in its folder, and the rule for teaching into a folder that holds one.

A session's folder holds what `wtp teach` writes (teach.mcap, program.json, teach.json), what
`wtp replay` adds (replay.mcap, trajectory.json), what `wtp report` adds (report.json,
report.html, plots/) and what `wtp export` writes there by default (trajectory.csv, ..., wtp_program.src).
Every one but the exports carries the session's run id; replay and report refuse a set whose ids
differ. A new replay removes the report and the exports made from the earlier one (`made_from_replay`).

Re-teach rule: teaching into a folder that already holds a session (or the `.part` recording of
an interrupted one) is refused, unless the caller replaces it (`wtp teach --force`; `wtp batch`
and `wtp demo` own their folders and always do): then every file of the old session is removed
first, so no old replay, trajectory or report is left beside the new teach.
"""

from __future__ import annotations

from pathlib import Path

from wtp.errors import ConfigError, WtpError
from wtp.files import OutputError, os_problem, prepare_output_file, read_input_text
from wtp.names import EXPORT_DEFAULT_NAMES

TEACH_FILES = ("teach.mcap", "program.json", "teach.json")
REPLAY_FILES = ("replay.mcap", "trajectory.json", "replay.interrupted.mcap")
REPORT_FILES = ("report.json", "report.html")
EXPORT_FILES = (*EXPORT_DEFAULT_NAMES.values(), "wtp_program.dat")
PART_FILES = ("teach.mcap.part", "replay.mcap.part")
SESSION_FILES = TEACH_FILES + REPLAY_FILES + REPORT_FILES + EXPORT_FILES + PART_FILES
INTERRUPTED_TEACH = "teach.mcap.part"


def no_session_folder(directory: Path, hint: str = "") -> WtpError:
    """The error for a DIR argument that is no folder: a file given for it (program.json, a .toml) says so; a
    missing one gets `hint` (what to run first)."""
    directory = Path(directory)
    if directory.exists() or directory.is_symlink():
        return WtpError(f"{directory}: is a file, not a session folder: give the folder `wtp teach --out` wrote")
    return WtpError(f"{directory}: no such folder{f' ({hint})' if hint else ''}")


def session_file_problem(path: Path) -> str | None:
    """Words for an output path that is one of a session's own files (or the folder's lock) in a folder that holds
    a session: writing there would replace it (an export, a URDF, a JUnit file or a tool file named
    program.json). None for any other path."""
    from wtp.files import LOCK_NAME

    path = Path(path)
    resolved = path.resolve()
    if resolved.name == LOCK_NAME:
        return f"is the lock file of {resolved.parent}, which wtp holds while it writes there"
    own = TEACH_FILES + REPLAY_FILES + REPORT_FILES + PART_FILES
    if resolved.name in own and existing_session_files(resolved.parent):
        return (f"is a file of the session in {resolved.parent} ({resolved.name}); writing there would replace "
                f"it: name another file")
    return None


def prepare_user_output_file(path: Path, what: str = "--out") -> Path:
    """`wtp.files.prepare_output_file` for a file a command's option names (--out, --junit), refusing a session's
    own file and a folder's lock too (`session_file_problem`): one line, an OutputError."""
    problem = session_file_problem(path)
    if problem is not None:
        raise OutputError(f"{what} {path}: {problem}")
    return prepare_output_file(path, what)


class FolderHoldsSession(WtpError):
    """The output folder already holds a taught session and the caller did not ask to replace it."""


def existing_session_files(folder: Path) -> list[str]:
    """The names of the session files present in `folder` (plots/ counts as one)."""
    folder = Path(folder)
    found = [name for name in SESSION_FILES if (folder / name).exists() or (folder / name).is_symlink()]
    plots = folder / "plots"
    if plots.is_symlink() or (plots.is_dir() and any(plots.glob("*.png"))):
        found.append("plots/")
    return found


def leftover_temporaries(folder: Path, names: tuple[str, ...] = SESSION_FILES) -> list[Path]:
    """The temporary files a killed wtp run left in a (locked) session folder for its files `names`, and for the
    plots in its plots/ with the default: `.NAME.XXXX.part`, as wtp.files and the replay's finished recording
    name them until their rename. Only wtp's own names: nothing of the user's."""
    folder = Path(folder)

    def named(path: Path) -> str:  # NAME of .NAME.XXXX.part
        return path.name[1:-len(".part")].rpartition(".")[0]

    found = [path for path in folder.glob(".*.part") if named(path) in names]
    plots = folder / "plots"
    if names == SESSION_FILES and plots.is_dir() and not plots.is_symlink():  # the report's: its plots and video
        found += [path for path in plots.glob(".*.part") if Path(named(path)).suffix in (".png", ".gif")]
    return sorted(found)


def claim_teach_folder(folder: Path, replace: bool) -> None:
    """Apply the re-teach rule to an existing, locked folder: refuse, or remove the old session's files (with the
    temporary files of a run killed there and an empty plots/ left)."""
    folder = Path(folder)
    found = existing_session_files(folder)
    leftovers = leftover_temporaries(folder)
    if not found and not leftovers:
        return
    if found and not replace:
        if INTERRUPTED_TEACH in found:
            raise FolderHoldsSession(f"{folder} holds an interrupted teach session ({INTERRUPTED_TEACH}): run "
                                     f"`wtp recover {folder}` to keep it, or teach again with --force to replace it")
        raise FolderHoldsSession(f"{folder} already holds a taught session ({', '.join(found)}): give --force to "
                                 f"replace it, or choose another --out")
    try:
        for name in found:
            if name == "plots/" and (folder / "plots").is_symlink():
                (folder / "plots").unlink()  # the link, not what it points to: that is not this session's
            elif name == "plots/":
                for plot in (folder / "plots").iterdir():
                    if plot.suffix in (".png", ".gif"):  # the report's plots and its replay.gif
                        plot.unlink()
            else:
                (folder / name).unlink()  # a planted link is removed, not followed
        for path in leftovers:
            path.unlink(missing_ok=True)
        plots = folder / "plots"
        if found and plots.is_dir() and not plots.is_symlink() and not any(plots.iterdir()):
            plots.rmdir()
    except OSError as e:
        raise OutputError(f"cannot replace the session in {folder}: {os_problem(e)}") from None


def made_from_replay(folder: Path) -> list[Path]:
    """The files in `folder` that were made from its current replay (the report, its plots, the exports): a new
    replay supersedes them. The plots of a plots/ that is a link are not this folder's (and not listed)."""
    folder = Path(folder)
    made = [folder / name for name in REPORT_FILES + EXPORT_FILES]
    plots = folder / "plots"
    if plots.is_dir() and not plots.is_symlink():
        made += sorted(p for p in plots.iterdir() if p.suffix in (".png", ".gif"))
    return made


def interrupted_teach_hint(folder: Path) -> str | None:
    """A sentence for replay/report when the folder holds an interrupted teach recording, else None."""
    folder = Path(folder)
    if (folder / INTERRUPTED_TEACH).exists():
        return (f"{folder / INTERRUPTED_TEACH}: a teach session here was interrupted before it finished; run "
                f"`wtp recover {folder}` to turn it into a recording and a program")
    return None


def run_id_of(path: Path, key: str = "run_id") -> str | None:
    """The run id (or another identity `key`) a session file carries: a JSON file's top-level key, or an MCAP
    recording's "wtp.recording" metadata; None when it has none. Unreadable files are a WtpError naming them."""
    path = Path(path)
    if path.suffix == ".mcap":
        from mcap.exceptions import McapError
        from mcap.reader import make_reader

        try:
            with open(path, "rb") as f:
                for record in make_reader(f).iter_metadata():
                    if record.name == "wtp.recording":
                        return record.metadata.get(key)
        except (OSError, McapError, ValueError, EOFError) as e:  # EOFError of an empty file says nothing
            why = str(e) or ("the file is empty" if path.stat().st_size == 0 else type(e).__name__)
            raise WtpError(f"{path}: not a readable recording: cannot read its metadata ({why})") from None
        return None
    import json

    try:
        data = json.loads(read_input_text(path))  # a regular file, bounded as every input
    except ConfigError as e:
        raise WtpError(f"{path}: cannot read ({e.problem})") from None
    except ValueError as e:
        raise WtpError(f"{path}: cannot read ({e})") from None
    if not isinstance(data, dict):  # a JSON list or number: not a session file (not "another run")
        raise WtpError(f"{path}: expected a JSON object, got {type(data).__name__}")
    value = data.get(key)
    return value if isinstance(value, str) else None


def check_same_run(folder: Path, names: tuple[str, ...], key: str = "run_id", advice: str = "") -> str | None:
    """The run id shared by the files `names` present in `folder`, or a WtpError naming two that differ.

    Files written before run ids carry none: a set where no file has one passes; a file without
    one among files with one does not."""
    folder = Path(folder)
    ids = [(name, run_id_of(folder / name, key)) for name in names if (folder / name).is_file()]
    known = [(name, value) for name, value in ids if value is not None]
    if not known:
        return None
    first_name, first = known[0]
    for name, value in ids:
        if value != first:
            shown = "none" if value is None else value[:12]
            raise WtpError(f"{folder / first_name} ({key} {first[:12]}) and {folder / name} ({key} {shown}) are "
                           f"from different runs{': ' + advice if advice else ''}")
    return first
