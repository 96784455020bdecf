"""The rules of every file tolalloc writes: where it may write (:func:`check_target`), how
(:func:`write_atomic`: a temporary file beside the target, fsynced and moved over it), and
whether an existing workbook is its own (:func:`is_tolalloc_output`, by the marker
:data:`MARKER_PROPERTY` that tolalloc.xlsxio writes into every results workbook).

Apart from the spreadsheet engine: the report, a batch's files, a manifest and the cached
templates are written here without loading openpyxl, which the workbook modules
(tolalloc.xlsxio, tolalloc.sheets) import.
"""
from __future__ import annotations

import io
import os
import re
import secrets
import stat
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import defusedxml.ElementTree as SafeET

from .errors import OutputError

__all__ = [
    "MARKER_PROPERTY",
    "STALE_TEMPORARY_SECONDS",
    "TEMPORARY_EXTRA",
    "check_target",
    "content_part",
    "is_tolalloc_output",
    "remove_stale_temporaries",
    "write_atomic",
]

#: Custom document property that marks a workbook written by tolalloc; its value is the version.
MARKER_PROPERTY = "tolalloc.output"


def check_target(path: str | os.PathLike, *, overwrite: bool = False,
                 ours: Callable[[Path], bool] | None = None, what: str = "the output",
                 other: str = "choose another file with -o") -> Path:
    """The rules of every file tolalloc writes (the results workbook, a report, a summary);
    return ``path``.  Only :func:`os.lstat` / :func:`os.stat` look at it, so a FIFO in its
    place is never opened.

    what : how the messages call the file ('the report'); other : the way out they offer
    ours : whether an existing regular file was written by tolalloc (then it is replaced
        without ``overwrite``); None: the caller checks that itself

    Raises
    ------
    OutputError  if ``path`` is a symbolic link (also a dangling one) and ``overwrite`` is
        false, a folder, not a regular file (a pipe, a device, a socket: even with
        ``overwrite``), in a missing or read-only folder, cannot be looked at (a name too long),
        or exists, is not ``ours`` and ``overwrite`` is false
    """
    path = Path(path)
    name = what[:1].upper() + what[1:]
    try:
        link = path.is_symlink()
        if link and not overwrite:
            raise OutputError(f"{name} '{path}' is a symbolic link to '{os.path.realpath(path)}'; "
                              "tolalloc does not write through a link unless asked: pass --force "
                              f"to write to where it points, or {other}.")
        info = os.stat(path) if path.exists() else None
        if info is not None and stat.S_ISDIR(info.st_mode):
            raise OutputError(f"{name} '{path}' is a folder; {other}.")
        if info is not None and not stat.S_ISREG(info.st_mode):
            raise OutputError(f"{name} '{path}' is not a regular file (a pipe, a device or a "
                              f"socket); tolalloc writes only files: {other}.")
        target = Path(os.path.realpath(path)) if link else path
        folder = target.parent if str(target.parent) else Path(".")
        if not folder.is_dir():
            raise OutputError(f"The folder '{folder}' of {what} does not exist; create it or "
                              f"{other}.")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise OutputError(f"The folder '{folder}' is not writable; {other}.")
        if info is not None and not overwrite and ours is not None and not ours(path):
            raise not_an_output(path, other)
    except OSError as error:
        raise OutputError(f"{name} '{path}' cannot be used ({error.strerror or error}); "
                          f"{other}.") from None
    return path


def not_an_output(path, other: str) -> OutputError:
    """The refusal to replace an existing file that is not one of tolalloc's outputs (an
    input, a template made by ``tolalloc new``, anyone's file): ``other`` says the way out."""
    return OutputError(f"'{path}' already exists and is not an output tolalloc wrote (a results "
                       f"workbook or report; a template or an input is kept); pass --force to "
                       f"replace it, or {other}.")


def is_tolalloc_output(path: str | os.PathLike) -> bool:
    """Return whether ``path`` is a workbook carrying tolalloc's :data:`MARKER_PROPERTY`.

    Reads only ``docProps/custom.xml`` of the package; a file that is not a zip package is not
    a tolalloc output.
    """
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # a FIFO would block the open
            return False
        with zipfile.ZipFile(path) as archive:
            part = content_part(archive, "docProps/custom.xml")
            if part is None:
                return False
            root = SafeET.fromstring(archive.read(part))
    except (OSError, zipfile.BadZipFile, SafeET.ParseError, NotImplementedError, RuntimeError,
            EOFError, ValueError):
        return False
    return any(el.get("name") == MARKER_PROPERTY for el in root)


def content_part(archive: zipfile.ZipFile, name: str) -> str | None:
    """Return the archive member called ``name`` (zip names are case-sensitive, OPC names are not)."""
    lowered = name.lower()
    for member in archive.namelist():
        if member.lower() == lowered:
            return member
    return None



STALE_TEMPORARY_SECONDS = 15 * 60
_TEMPORARY = re.compile(r"^\..+\.[0-9a-f]{8}\.tmp$")


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Delete ``.NAME.xxxxxxxx.tmp`` files beside ``path`` (the pattern of
    :func:`_temporary_beside`) older than :data:`STALE_TEMPORARY_SECONDS`: a run killed before
    its atomic rename leaves one; a run in progress renames its own within seconds."""
    folder = path.parent if str(path.parent) else Path(".")
    prefix = f".{path.name}."
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        if not (entry.name.startswith(prefix) and _TEMPORARY.match(entry.name)):
            continue
        try:
            if entry.is_file(follow_symlinks=False) and \
                    now - entry.stat(follow_symlinks=False).st_mtime > STALE_TEMPORARY_SECONDS:
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def _temporary_beside(path: Path) -> tuple[Path, int]:
    """Create a new empty file in ``path``'s folder (mode 0666 minus umask); return it and its fd."""
    remove_stale_temporaries(path)
    for _ in range(100):
        candidate = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            return candidate, os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as error:
            raise OutputError(f"Cannot write in the folder of '{path}': {error.strerror or error}; "
                              "check its permissions, or choose another file with -o.") from error
    raise OutputError(f"Cannot create a temporary file beside '{path}'; clean up .{path.name}.*.tmp files.")


def _fsync_folder(folder: Path) -> None:
    if not hasattr(os, "O_DIRECTORY"):
        return
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on folders; the data itself is already synced
    finally:
        os.close(fd)


#: what :func:`_temporary_beside` adds to a name: ``.NAME.xxxxxxxx.tmp``
TEMPORARY_EXTRA = len(".") + len(".00000000.tmp")


def write_atomic(path: str | os.PathLike, data: bytes | Callable[[io.BufferedWriter], None], *,
                 follow_link: bool = True) -> Path:
    """Write ``data`` (bytes, or a function writing to a binary file) to ``path``: every file
    tolalloc writes is written here, after :func:`check_target` (or the batch folder's check).

    The bytes go to a new temporary file in the target's folder, are fsynced and moved over
    the target with :func:`os.replace` (its permissions kept), so a failure leaves the target
    as it was and a reader never sees half a file.  A symbolic link (allowed by ``--force``)
    is followed when ``follow_link`` (the user named it: the file it points to is replaced,
    the link kept), else the link itself is replaced (a batch's own files in its folder).
    Return the path written.

    Raises
    ------
    OutputError  if the file cannot be written (the target is left as it was)
    """
    path = Path(path)
    if follow_link and path.is_symlink():
        path = Path(os.path.realpath(path))  # update the file the link points to, keep the link
    try:
        info = os.lstat(path)
    except OSError:
        info = None
    mode = stat.S_IMODE(info.st_mode) if info is not None and stat.S_ISREG(info.st_mode) else None
    temporary, fd = _temporary_beside(path)
    try:
        with os.fdopen(fd, "wb") as handle:
            if callable(data):
                data(handle)
            else:
                handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        if mode is not None:
            os.chmod(temporary, mode)
        os.replace(temporary, path)
    except OSError as error:
        temporary.unlink(missing_ok=True)
        raise OutputError(f"Cannot write '{path}': {error.strerror or error}; close the file if an "
                          "application has it open, check the folder's permissions and free "
                          "space, or choose another file.") from error
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent if str(path.parent) else Path("."))
    return path
