"""Output files and folders: written whole or not at all, inside the folder the user chose, one run at a time.

- `write_bytes_atomic` (and the text/JSON forms) writes a new temporary file beside the target,
  created exclusively (`O_EXCL`: never through a planted link, never onto another writer's
  file), and renames it into place; on any failure (a full disk, a read-only folder) the
  temporary file is removed and an `OutputError` names the file.
- `write_all_atomic` writes several files that belong together as one: all written under temporary
  names first, then renamed; a failure while writing leaves every one of them as it was.
- `output_folder` makes the folder a run writes into (one line if it cannot: a file in the way,
  no permission).
- `FolderLock` is an advisory lock (`fcntl.flock`) on `DIR/.wtp.lock`, held while a command
  writes into DIR: a second teach, replay or report into the same folder refuses at once. The
  operating system releases it when the process ends, however it ends.
- `new_run_id` is the identity of one teach session, written into each of its outputs so that a
  set of files from two different runs is recognised and refused.
- `read_input_bytes` reads a file the user named (a program, a tool, program.json): a regular file of
  a bounded size, so that /dev/zero, a named pipe or a folder is one line, not a hang or a full memory
  (every wtp reader of a session file bounds it so, the run-id check too).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import signal
import stat
import tempfile
import threading
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

from wtp.errors import ConfigError, WtpError

LOCK_NAME = ".wtp.lock"


class OutputError(WtpError):
    """An output file or folder cannot be written (full disk, no permission, a file in the way)."""


INPUT_BYTES_MAX = 64 * 1024 * 1024
"""A configuration or program file is at most this long [bytes]: the largest a person writes or a session
writes (program.json of a 2 h session is a few MB); above it, it is not one (a disk image, a log)."""


def read_input_bytes(path: Path, limit: int | None = INPUT_BYTES_MAX) -> bytes:
    """The bytes of an input file, or a ConfigError (file, "", the problem) when it is missing, unreadable,
    not a regular file (a folder, a device such as /dev/zero, a named pipe: opened without waiting for a
    writer) or longer than `limit` bytes (None: any length, for what a long replay writes)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise ConfigError(path, "", "no such file") from None
    except OSError as e:
        raise ConfigError(path, "", f"cannot read: {os_problem(e)}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = "a folder" if stat.S_ISDIR(info.st_mode) else "a device, pipe or socket"
            raise ConfigError(path, "", f"is {kind}, not a file")
        if limit is not None and info.st_size > limit:
            raise _too_long(path, info.st_size, limit)
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read() if limit is None else f.read(limit + 1)
    except OSError as e:
        raise ConfigError(path, "", f"cannot read: {os_problem(e)}") from None
    finally:
        os.close(fd)
    if limit is not None and len(data) > limit:  # it grew while being read
        raise ConfigError(path, "", f"is longer than {_megabytes(limit)}; an input file is at most that")
    return data


def _too_long(path: Path, size: int, limit: int) -> ConfigError:
    return ConfigError(path, "", f"is {_megabytes(size)} long; an input file is at most {_megabytes(limit)}")


def file_problem(path: Path) -> str | None:
    """None for a regular file (or a link to one); else what it is instead: "missing", "is a folder, not a file",
    "is a device, pipe or socket, not a file" (words for a message naming the path)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "missing"
    except OSError as e:
        return f"cannot be read: {os_problem(e)}"
    if stat.S_ISREG(mode):
        return None
    return "is a folder, not a file" if stat.S_ISDIR(mode) else "is a device, pipe or socket, not a file"


def _megabytes(n: int) -> str:
    return f"{n / 2**20:.3g} MB"


def read_input_text(path: Path, limit: int | None = INPUT_BYTES_MAX) -> str:
    """`read_input_bytes` decoded as UTF-8, without the byte-order mark some editors put first (a ConfigError
    when it is not UTF-8)."""
    try:
        return read_input_bytes(path, limit).decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ConfigError(path, "", "not UTF-8 text") from None


def os_problem(error: OSError) -> str:
    """The human part of an OSError ("No space left on device")."""
    return error.strerror or str(error)


_HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextmanager
def signals_held():
    """Ctrl-C, SIGTERM and SIGHUP inside the block are delivered when it ends (to whatever handles
    them then: a session's deferral, the command's one-line refusal, the default end), so that an
    atomic write is never cut between its temporary file and its rename, nor a set of renames
    half done, and no temporary file is left behind. Main thread only (elsewhere: no effect)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = {signum: signal.signal(signum, lambda signum, frame: received.append(signum))
                for signum in _HELD_SIGNALS}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)
        for signum in dict.fromkeys(received):
            signal.raise_signal(signum)


def write_bytes_atomic(path: Path, data: bytes, check: Callable[[Path], None] | None = None) -> None:
    """Write bytes to path atomically (no half-written file under the final name, ever).

    The bytes go to a fresh temporary file in the same folder (created exclusively), `check(temp)`
    may inspect it before it is renamed onto `path` (an exception keeps `path` as it was). A signal
    meanwhile is delivered once it is done (`signals_held`).
    """
    with signals_held():
        _write_bytes_atomic(Path(path), data, check)


def _write_bytes_atomic(path: Path, data: bytes, check: Callable[[Path], None] | None) -> None:
    try:
        fd, temp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    except OSError as e:
        raise OutputError(f"cannot write {path}: {os_problem(e)}") from None
    temp = Path(temp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(temp, 0o644)  # mkstemp's 0600 is for the temporary name only
        if check is not None:
            try:
                check(temp)
            except ConfigError as e:  # it names the temporary file, which is about to go: name the target
                if e.path != str(temp):
                    raise
                raise ConfigError(path, e.key, f"{e.problem} (not written)") from None
        os.replace(temp, path)
    except OSError as e:
        raise OutputError(f"cannot write {path}: {os_problem(e)}") from None
    finally:
        try:
            temp.unlink(missing_ok=True)
        except OSError:
            pass  # nothing was created, or the folder turned read-only: the original error says more


def write_all_atomic(files: list[tuple[Path, bytes]], staged: list[tuple[Path, Path]] = (),
                     superseded: list[Path] = ()) -> None:
    """Write several files as one: each to a fresh temporary file beside its target first, then (all of them
    written) each renamed into place, in the order given. A failure while writing (a full disk) removes the
    temporary files and leaves every target as it was, so a set that belongs together (a report's plots,
    page and report.json) is never half new, half an earlier run's; renaming needs no space.

    `staged`: (temporary file, target) pairs already written by the caller (a recording), renamed first with
    the others, or removed with them on a failure. `superseded`: files made from what these replace (a
    report from the earlier replay), removed once the renames are done. A signal meanwhile is delivered
    once it is done (`signals_held`): the renames and removals are all done or none."""
    with signals_held():
        _write_all_atomic(files, staged)
        try:
            for path in superseded:
                Path(path).unlink(missing_ok=True)
        except OSError as e:
            raise OutputError(f"cannot remove {path}, made from the earlier run: {os_problem(e)}") from None


def _write_all_atomic(files: list[tuple[Path, bytes]], staged) -> None:
    staged = [(Path(temp), Path(path)) for temp, path in staged]
    try:
        for path, data in files:
            path = Path(path)
            try:
                fd, temp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
            except OSError as e:
                raise OutputError(f"cannot write {path}: {os_problem(e)}") from None
            staged.append((Path(temp_name), path))
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
                os.chmod(temp_name, 0o644)
            except OSError as e:
                raise OutputError(f"cannot write {path}: {os_problem(e)}") from None
        for temp, path in staged:
            try:
                os.replace(temp, path)
            except OSError as e:
                raise OutputError(f"cannot write {path}: {os_problem(e)}") from None
    finally:
        for temp, _ in staged:
            try:
                temp.unlink(missing_ok=True)
            except OSError:
                pass


def write_text_atomic(path: Path, text: str, check: Callable[[Path], None] | None = None) -> None:
    """Write UTF-8 text to path atomically."""
    write_bytes_atomic(path, text.encode(), check)


def write_json_atomic(path: Path, data: object) -> None:
    """Serialise first (strict JSON: no NaN), then write atomically."""
    write_text_atomic(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def output_folder(path: Path, what: str = "--out") -> Path:
    """The folder `path`, created with its parents if needed; an OutputError in one line if it cannot be."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputError(f"{what} {path}: a file is in the way of the folder") from None
    except OSError as e:
        raise OutputError(f"{what} {path}: cannot create the folder: {os_problem(e)}") from None
    return path


def own_sub_folder(path: Path, what: str) -> Path:
    """`output_folder` for a folder wtp keeps inside the user's (DIR/plots): a link there is refused, since
    writing through it would put files outside the folder the user chose."""
    path = Path(path)
    if path.is_symlink():
        raise OutputError(f"{what} {path}: is a link (to {os.readlink(path)}); wtp writes only inside "
                          f"{path.parent}: remove the link, or copy the plots where they are wanted after the report")
    return output_folder(path, what)


class FolderLocked(WtpError):
    """Another wtp process is writing into the folder; `holder` is its note ("wtp teach, pid 123")."""

    def __init__(self, message: str, holder: str):
        super().__init__(message)
        self.holder = holder


class FolderLock:
    """An exclusive advisory lock on DIR (the file DIR/.wtp.lock), released by `release` or the process's end.

    Args:
        folder: an existing folder.
        command: what takes the lock ("teach"), recorded in the lock file for the refusal message.
        name: the lock file's name in DIR (a study's folder has its own, `.lock`).
    """

    def __init__(self, folder: Path, command: str, name: str = LOCK_NAME):
        self.folder = Path(folder)
        path = self.folder / name
        try:
            self._fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise OutputError(f"{path}: is a symbolic link; remove it") from None
            raise OutputError(f"cannot lock {self.folder}: {os_problem(e)}") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            holder = _read_holder(self._fd)
            os.close(self._fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise FolderLocked(f"{self.folder} is in use by another wtp run ({holder}); wait for it to end "
                                   f"or choose another folder", holder) from None
            raise OutputError(f"cannot lock {self.folder}: {os_problem(e)}") from None
        try:
            os.ftruncate(self._fd, 0)
            os.write(self._fd, f"wtp {command}, pid {os.getpid()}\n".encode())
        except OSError:
            pass  # the lock holds without its note (a full disk)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 200, 0).decode(errors="replace").strip()
    except OSError:
        text = ""
    return text or "pid unknown"


def locked_output_folder(path: Path, command: str, what: str = "--out") -> FolderLock:
    """`output_folder` then its lock, for a command that writes there."""
    return FolderLock(output_folder(path, what), command)


def new_run_id() -> str:
    """A fresh identity for one teach session (32 hex digits)."""
    return uuid.uuid4().hex


def prepare_output_file(path: Path, what: str = "") -> Path:
    """The path of a single output file the user named: its folder created if missing; a WtpError
    (one line) when it names a folder, a link, a device or pipe, or cannot be created. (A command's --out also
    refuses a session's own file: wtp.teach.outputs.prepare_user_output_file.)"""
    path = Path(path)
    label = f"{what} {path}" if what else str(path)
    if path.is_symlink():  # /dev/stdout is one: the rename that puts a whole file in place would replace the link
        raise OutputError(f"{label}: is a link (to {os.readlink(path)}); wtp writes a file whole and renames it "
                          f"into place, which would replace the link: name the file itself")
    if path.is_dir():
        raise OutputError(f"{label}: is a folder; name the file to write")
    if path.exists() and not path.is_file():  # /dev/null: renamed over, it would be a file after (as root)
        raise OutputError(f"{label}: is a device, pipe or socket; name a regular file to write")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{label}: cannot create the folder {path.parent}: {os_problem(error)}") from None
    return path
