"""A batch output folder's manifest: the one file that says which of the folder's files make
one complete batch.

``manifest.json`` is the last file a batch writes into its folder, atomically
(:func:`tolalloc.files.write_atomic`): it names the run (the tool and its version, when it
was written, the batch seed, the options) and every file the run wrote, each input's
``STEM.json`` and ``STEM.results.xlsx`` and the summary files, with the SHA-256 of each. A
batch run into an existing folder first removes the old manifest (one unlink, before any of
its own files is written), so a run killed half-way never leaves an old manifest beside new
files. Whoever reads the folder (``tolalloc report OUTDIR``) reads only the files the
manifest names and checks their hashes; a folder without a manifest, or one whose files no
longer match it, is an incomplete batch (an :class:`~tolalloc.errors.InputError`, exit 2).
"""
from __future__ import annotations

import json
import os
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path

from . import __version__
from .errors import InputError, OutputError
from .iotools import file_sha256, read_regular
from .files import write_atomic

__all__ = ["MANIFEST", "MANIFEST_VERSION", "remove_manifest", "write_manifest",
           "read_manifest"]

MANIFEST = "manifest.json"
#: the layout of the manifest (a later layout gets a new number)
MANIFEST_VERSION = 1


def remove_manifest(folder: str | os.PathLike) -> None:
    """Remove the folder's manifest (a link planted in its place too, not what it points to),
    before a batch writes anything there (module docstring).

    Raises
    ------
    OutputError  if it exists and cannot be removed (the batch must not start then)
    """
    path = Path(folder) / MANIFEST
    try:
        os.unlink(path)
    except FileNotFoundError:
        return
    except OSError as error:
        raise OutputError(f"'{path}' cannot be removed ({error.strerror or error}); a batch "
                          "removes the old manifest before it writes anything. Choose another "
                          "folder with -o.") from None


def write_manifest(folder: str | os.PathLike, run: dict, inputs: Sequence[dict],
                   summary: Sequence[str], *, now: datetime | None = None) -> Path:
    """Write the manifest of a finished batch into ``folder`` (last, atomically); return it.

    run : what names the run (seed, options, base); inputs : per input its ``name``,
    ``status`` and ``files`` (names in the folder) it wrote; summary : the summary files'
    names. Every named file is hashed as it is now on disk.

    Raises
    ------
    OutputError  if a named file cannot be read or the manifest cannot be written
    """
    folder = Path(folder)

    def hashed(name: str) -> dict:
        try:
            return {"name": name, "sha256": file_sha256(folder / name)}
        except (OSError, InputError) as error:
            raise OutputError(f"'{folder / name}' cannot be read back for the manifest "
                              f"({error}); run the batch again.") from None

    document = {
        "tool": {"name": "tolalloc", "version": __version__},
        "manifest": MANIFEST_VERSION,
        "written": (now or datetime.now().astimezone()).isoformat(timespec="seconds"),
        "run": run,
        "inputs": [{"name": item.get("name"), "status": item.get("status"),
                    "files": [hashed(n) for n in item.get("files") or []]} for item in inputs],
        "summary": [hashed(n) for n in summary],
    }
    return write_atomic(folder / MANIFEST, json.dumps(document, indent=1, allow_nan=False)
                        .encode("utf-8"), follow_link=False)


def _incomplete(folder: Path, why: str) -> InputError:
    return InputError(f"'{folder}' is not a complete batch output: {why}. Its files may be of "
                      "different runs (a batch killed before it finished, or one still "
                      "running, leaves no manifest): run the batch again into this folder, or "
                      "into a new one.")


def read_manifest(folder: str | os.PathLike) -> dict:
    """The manifest of a batch folder, every file it names checked against its SHA-256.

    Returns the manifest with ``files``: the set of the names it lists (in ``folder``).

    Raises
    ------
    InputError  when there is no manifest, it is not one, or a file it names is missing or
        changed (module docstring)
    """
    folder = Path(folder)
    path = folder / MANIFEST
    if not os.path.lexists(path):
        raise _incomplete(folder, f"it holds no {MANIFEST}")
    try:
        document = json.loads(read_regular(path).decode("utf-8"))
    except (OSError, InputError, UnicodeDecodeError, ValueError) as error:
        raise _incomplete(folder, f"{MANIFEST} cannot be read ({error})") from None
    records = []
    if isinstance(document, dict) and document.get("manifest") == MANIFEST_VERSION:
        records = [f for item in document.get("inputs") or [] if isinstance(item, dict)
                   for f in item.get("files") or []] + list(document.get("summary") or [])
    if not records or not all(isinstance(r, dict) and isinstance(r.get("name"), str)
                              and isinstance(r.get("sha256"), str) for r in records):
        raise _incomplete(folder, f"{MANIFEST} is not a tolalloc batch manifest (layout "
                          f"{MANIFEST_VERSION})")
    problems = []
    for record in records:
        name = record["name"]
        if Path(name).name != name or name in ("", ".", ".."):
            problems.append(f"{name!r} is not a file name in the folder")
            continue
        try:
            digest = file_sha256(folder / name)
        except (OSError, InputError):
            problems.append(f"{name} is missing")
            continue
        if digest != record["sha256"]:
            problems.append(f"{name} changed after the batch wrote it")
    if problems:
        raise _incomplete(folder, "; ".join(problems[:5])
                          + (f" (and {len(problems) - 5} more)" if len(problems) > 5 else ""))
    document["files"] = {r["name"] for r in records}
    return document
