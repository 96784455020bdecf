"""The plan of a batch: which files are its inputs, what their output files are called and
which seed each runs with.

Inputs
------
Files, folders (their workbook files, not their subfolders: .xlsx, .xlsm, .xls, .ods, .csv,
.tsv) and glob patterns, in the order given (a folder's files and a pattern's matches by name).
tolalloc's own outputs are never inputs, so running the same command twice gives the same
batch, wherever they lie: any workbook that carries tolalloc's output marker
(:func:`tolalloc.files.is_tolalloc_output`: a results workbook, a summary, a results copy
under another name; recognised by that marker, never by the name, so a supplier's own
``X.results.xlsx`` is an input), a batch summary CSV (by its header), JSON documents, the base
itself, lock files and hidden files; a file named twice is taken once. A folder's or a
pattern's symbolic links are followed only when named on the command line (skipped as "a
link not named on the command line", "a dead link"), FIFOs, devices and sockets are skipped
unopened. A user's workbook is an input wherever it lies, the output folder too (``batch
suppliers/*.xlsx -o suppliers/`` writes the results beside the inputs). Each one skipped is
listed with its reason (:attr:`~tolalloc.batch.result.BatchResult.skipped`). Measurement files
named ``STEM.measured*.EXT`` beside a supplier file ``STEM.xlsx`` are that supplier's
measurements (or ``--measured SUPPLIER=FILE``).

Seeds
-----
Every input's Monte Carlo seed is decided by its content and the batch seed, never by the
order, the number of jobs or where it runs: ``derive_seed(batch seed, digest)``, the first
32-bit word of ``SeedSequence([batch seed, digest])``, with the digest the SHA-256 of the
input's bytes (of several files, a build with its base, supplier and measurement files: the
SHA-256 of their SHA-256 digests, in order). The batch seed is
``--seed``, else for a build the base's Settings seed (else 0); a whole workbook without
``--seed`` keeps its own Settings seed, as ``tolalloc run`` does (without one:
``derive_seed(0, digest)``). The seed used is recorded per input.

"""
from __future__ import annotations

import glob
import hashlib
import os
import stat
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import TEMPORARY_EXTRA, is_tolalloc_output
from ..iotools import file_sha256
from ..pipeline import RunOptions
from .output import is_summary_csv
from .result import COMBINATION, SUPPLIER, WORKBOOK, Skipped, Source

#: files a folder contributes as inputs
WORKBOOK_SUFFIXES = (".xlsx", ".xlsm", ".xls", ".ods", ".csv", ".tsv")
#: a measurement file beside its supplier file: STEM.measured*.EXT
MEASURED_MARK = ".measured"


def derive_seed(batch_seed: int, digest: str) -> int:
    """An input's seed from the batch seed and its content digest (module docstring)."""
    sequence = np.random.SeedSequence([int(batch_seed), int(digest, 16)])
    return int(sequence.generate_state(1, np.uint32)[0])


@dataclass(frozen=True)
class Task:
    """One input of a batch (picklable: it crosses to the workers).

    name : how people call it ('A.xlsx', 'A.xlsx+B.xlsx'); stem : its output files' stem
    kind : 'workbook', 'supplier' or 'combination'
    files : the workbook, or the supplier files; measured : (measurement file, index of the
        file in ``files`` whose supplier made the parts)
    seed : the run's seed, or None for the workbook's own (then ``fallback`` when it has none)
    """

    index: int
    name: str
    stem: str
    kind: str
    files: tuple[Source, ...]
    measured: tuple[tuple[Source, int], ...] = ()
    seed: int | None = None
    fallback: int = 0
    seed_from: str = ""

    @property
    def sources(self) -> tuple[Source, ...]:
        return self.files + tuple(s for s, _ in self.measured)


@dataclass(frozen=True)
class BatchPlan:
    """The tasks of a batch and the files that are not inputs."""

    tasks: tuple[Task, ...]
    skipped: tuple[Skipped, ...]
    base: Source | None = None
    seed: int | None = None


def _has_magic(text: str) -> bool:
    """Whether ``text`` is a glob pattern (holds *, ? or [)."""
    return any(ch in text for ch in "*?[")


def _is_measurement_file(path: Path) -> bool:
    return MEASURED_MARK in path.name.lower()


def _not_followed(path: Path) -> str | None:
    """Why a file a folder or a pattern gives (not named on the command line) is not read:
    a symbolic link (followed only when named: a link to a system file would be quoted into
    the summary), a FIFO, or another file that is not a regular file; None for a
    regular file (checked by ``lstat``, without opening it)."""
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return None  # gone meanwhile: its read says so
    if stat.S_ISLNK(mode):
        return "a link not named on the command line" if path.exists() else "a dead link"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
        return "not a regular file (a device or a socket)"
    return None


def _found(candidates, skipped: list[Skipped]) -> list[Path]:
    """The regular files among a folder's or a pattern's ``candidates``; the others are
    skipped with their reason (:func:`_not_followed`), folders silently."""
    files = []
    for path in candidates:
        why = _not_followed(path)
        if why is not None:
            skipped.append(Skipped(path, why))
        elif path.is_file():
            files.append(path)
    return files


def _why_not_an_input(path: Path, excluded: dict[Path, str]) -> str | None:
    """The reason a file is not an input (module docstring), or None."""
    resolved = path.resolve()
    if resolved in excluded:
        return excluded[resolved]
    name = path.name.lower()
    if name.startswith("~$") or name.startswith(".~lock."):
        return "a lock file of an open workbook"
    if name.endswith(".json"):
        return "a JSON document, not a workbook"
    # by what tolalloc writes into its outputs, not by their name: a supplier's own
    # 'X.results.xlsx' is an input
    if path.suffix.lower() in (".xlsx", ".xlsm") and is_tolalloc_output(path):
        return ("a tolalloc results workbook" if name.endswith((".results.xlsx",
                                                                ".results.xlsm"))
                else "written by tolalloc (it carries tolalloc's output marker)")
    if is_summary_csv(path):
        return "a tolalloc batch summary"
    return None


def expand_inputs(patterns: Sequence[str | os.PathLike], *, excluded: dict[Path, str] | None = None
                  ) -> tuple[list[Path], list[Path], list[Skipped]]:
    """(inputs, measurement files, skipped) of files, folders and glob patterns (module
    docstring). A named file that does not exist is kept (its read fails and says so).

    Raises
    ------
    InputError  for a pattern or folder that gives no file
    """
    excluded = {Path(p).resolve(): why for p, why in (excluded or {}).items()}
    inputs: list[Path] = []
    measured: list[Path] = []
    skipped: list[Skipped] = []
    seen: dict[Path, Path] = {}
    problems = []
    for given in patterns:
        text = str(given)
        path = Path(text)
        explicit = True
        if path.is_dir():
            candidates = sorted(path.iterdir(), key=lambda p: p.name.lower())
            candidates = [p for p in candidates if p.suffix.lower() in WORKBOOK_SUFFIXES
                          or (_is_measurement_file(p) and p.suffix.lower() in (".txt",))]
            hidden = [p for p in candidates if p.name.startswith(".")
                      and not p.name.startswith(".~lock.")]
            candidates = _found([p for p in candidates if p not in hidden], skipped)
            explicit = False
            if not candidates:
                problems.append(f"{path}: the folder holds no workbook (.xlsx, .xlsm, .xls, "
                                ".ods, .csv)")
        elif not path.exists() and _has_magic(text):
            candidates = _found(sorted((Path(p) for p in glob.glob(text, recursive=True)),
                                       key=lambda p: str(p).lower()), skipped)
            explicit = False
            if not candidates:
                problems.append(f"{text}: no file matches the pattern")
        else:
            candidates = [path]
        for candidate in candidates:
            key = candidate.resolve()
            if key in seen:
                if explicit or seen[key] != candidate:
                    skipped.append(Skipped(candidate, f"given twice (as {seen[key]})"))
                continue
            seen[key] = candidate
            if not candidate.exists():
                inputs.append(candidate)
                continue
            why = _why_not_an_input(candidate, excluded)
            if why is not None:
                skipped.append(Skipped(candidate, why))
            elif _is_measurement_file(candidate):
                measured.append(candidate)
            else:
                inputs.append(candidate)
    if problems:
        raise InputError([p + "; name existing files, folders or glob patterns" for p in problems])
    return inputs, measured, skipped


def _owner(measurement: Path, files: Sequence[Path]) -> Path | None:
    """The supplier file a STEM.measured* file belongs to: STEM.* in the same folder."""
    stem = measurement.name[:measurement.name.lower().index(MEASURED_MARK)].lower()
    for path in files:
        if path.stem.lower() == stem and path.parent.resolve() == measurement.parent.resolve():
            return path
    return None


def _parse_measured(pairs: Sequence[str]) -> list[tuple[str, list[Path]]]:
    """``SUPPLIER=FILE[,FILE...]`` pairs of --measured."""
    result = []
    problems = []
    for pair in pairs:
        supplier, sep, files = str(pair).partition("=")
        if not sep or not supplier.strip() or not files.strip():
            problems.append(f"--measured {pair!r}: write SUPPLIER=FILE (the supplier sheet, '=', "
                            "its measurement files separated by commas)")
            continue
        found = []
        for part in files.split(","):
            pattern = _has_magic(part)
            matches = sorted(glob.glob(part.strip())) if pattern else [part.strip()]
            if not matches:
                problems.append(f"--measured {pair!r}: no file matches '{part.strip()}'")
            for match in map(Path, matches):
                why = _not_followed(match) if pattern else None  # a named file is read as named
                if why is not None:
                    problems.append(f"--measured {pair!r}: '{match}' matches '{part.strip()}' "
                                    f"but is {why}; name it on the command line to read it")
                else:
                    found.append(match)
        result.append((supplier.strip(), found))
    if problems:
        raise InputError(problems)
    return result


def _combination_members(text: str) -> list[Path]:
    """``A.xlsx+B.xlsx`` -> [A.xlsx, B.xlsx] (a file whose own name holds '+' stays whole)."""
    if Path(text).exists():
        return [Path(text)]
    return [Path(part) for part in text.split("+") if part]


#: the longest ending a batch puts after an output stem: '.results.xlsx', inside the name of
#: the temporary file it is written through (``.NAME.xxxxxxxx.tmp``, files.write_atomic)
LONGEST_ENDING = len(".results.xlsx") + TEMPORARY_EXTRA


def name_max(folder: str | os.PathLike | None) -> int:
    """The longest file name, in bytes, that ``folder``'s file system takes (its nearest
    existing ancestor's; at most 255, which the batch's temporary folder takes too)."""
    place = Path(folder).absolute() if folder is not None else Path.cwd()
    while not place.is_dir() and place != place.parent:
        place = place.parent
    try:
        return min(255, os.pathconf(place, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):  # no pathconf (Windows): the common limit
        return 255


def shortened(stem: str, limit: int) -> str:
    """``stem`` in Unicode NFC, cut to at most ``limit`` bytes (the file system's encoding)
    and then ending in '~' and 10 hex digits of the SHA-256 of the whole stem, so two long
    names that share their start still differ."""
    stem = unicodedata.normalize("NFC", stem)
    if len(os.fsencode(stem)) <= limit:
        return stem
    tag = "~" + hashlib.sha256(os.fsencode(stem)).hexdigest()[:10]
    cut = stem[:limit]
    while cut and len(os.fsencode(cut + tag)) > limit:
        cut = cut[:-1]
    return cut + tag


def _stem_key(stem: str) -> str:
    """What makes two output stems the same file on a case-insensitive, normalising file
    system (Windows, macOS): the casefolded NFC text."""
    return unicodedata.normalize("NFC", unicodedata.normalize("NFC", stem).casefold())


def output_stem(stem: str, used: set[str], limit: int = 255 - LONGEST_ENDING) -> str:
    """The output stem of an input: :func:`shortened` to ``limit`` bytes, and unique among
    the keys in ``used`` (:func:`_stem_key`; 'summary' is the batch's own) with '-2', '-3'...;
    its key is added to ``used``."""
    candidate, number = shortened(stem, limit), 2
    while _stem_key(candidate) in used or _stem_key(candidate) == "summary":
        candidate = shortened(stem, limit - len(f"-{number}")) + f"-{number}"
        number += 1
    used.add(_stem_key(candidate))
    return candidate


def _combinations(combine: Sequence[str], excluded: dict[Path, str]) -> list[list[Path]]:
    """The members of each --combine ``A.xlsx+B.xlsx``; every problem raised at once."""
    excluded = {k.resolve(): v for k, v in excluded.items()}
    combinations = []
    problems = []
    for text in combine:
        members = _combination_members(text)
        for member in members:
            if not member.exists():
                problems.append(f"--combine {text}: '{member}' does not exist")
            else:
                why = _why_not_an_input(member, excluded)
                if why is not None:
                    problems.append(f"--combine {text}: '{member}' is {why}; a combination "
                                    "is made of supplier sheets")
        if len({m.resolve() for m in members}) < len(members):
            problems.append(f"--combine {text}: a file is named twice")
        combinations.append(members)
    if problems:
        raise InputError(problems)
    return combinations


def _attached(every_file: Sequence[Path], measurement_files: list[Path],
              skipped: list[Skipped], measured: Sequence[str]) -> dict[Path, list[Path]]:
    """{resolved input: its measurement files}: those beside it (found by the patterns, or
    its STEM.measured* siblings: added to ``measurement_files``), and those of --measured;
    a measurement file without its supplier file is added to ``skipped``."""
    attached: dict[Path, list[Path]] = {}
    found = {m.resolve() for m in measurement_files}
    for path in every_file:  # a file named alone: its STEM.measured* siblings too
        if path.parent.is_dir():
            prefix = (path.stem + MEASURED_MARK).lower()
            listed = {s.path for s in skipped}
            siblings = [p for p in sorted(path.parent.iterdir(), key=lambda p: p.name.lower())
                        if p.name.lower().startswith(prefix) and p.resolve() not in found
                        and p not in listed]
            for sibling in _found(siblings, skipped):
                found.add(sibling.resolve())
                measurement_files.append(sibling)
    for measurement in measurement_files:
        owner = _owner(measurement, every_file)
        if owner is None:
            skipped.append(Skipped(measurement, "a measurement file without its supplier file "
                                   "(STEM.xlsx beside STEM.measured...)"))
        else:
            attached.setdefault(owner.resolve(), []).append(measurement)
    for supplier, files in _parse_measured(measured):
        owner = next((p for p in every_file if str(p) == supplier or p.name == supplier
                      or p.resolve() == Path(supplier).resolve()), None)
        if owner is None:
            raise InputError(f"--measured {supplier}=...: '{supplier}' is not one of the "
                             "batch's supplier sheets or workbooks")
        for file in files:
            attached.setdefault(owner.resolve(), []).append(file)
    return attached


def _content(parts: Sequence[Source]) -> str:
    """The digest an input's seed derives from (module docstring, Seeds)."""
    if len(parts) == 1 and parts[0].sha256:  # one file: its own SHA-256
        return parts[0].sha256
    digest = hashlib.sha256()  # several: the SHA-256 of their SHA-256 digests, in order
    for s in parts:
        digest.update(bytes.fromhex(s.sha256) if s.sha256 else s.path.name.encode())
    return digest.hexdigest()


def _seed(kind: str, content: str, batch_seed: int | None,
          base_seed: int | None) -> tuple[int | None, str]:
    """(seed, where it comes from) of an input (module docstring, Seeds); None: the
    workbook's own."""
    if kind == WORKBOOK:
        if batch_seed is None:
            return None, "the workbook's own"
        return (derive_seed(batch_seed, content),
                f"derived from the batch seed {batch_seed} and the input's SHA-256")
    start = batch_seed if batch_seed is not None else (base_seed or 0)
    return (derive_seed(start, content),
            f"derived from the {'batch' if batch_seed is not None else 'base'} seed {start} "
            "and the SHA-256 of the base and the input's files")


def plan_batch(paths: Sequence[str | os.PathLike] = (), options: RunOptions | None = None, *,
               base: str | os.PathLike | None = None, base_seed: int | None = None,
               combine: Sequence[str] = (), measured: Sequence[str] = (),
               output: str | os.PathLike | None = None) -> BatchPlan:
    """The tasks of a batch (module docstring: inputs, seeds).

    base_seed : the base design's own Settings seed (read by the caller)

    Raises
    ------
    InputError  for no input, a pattern that gives no file, --combine without --base, a
        combination member that does not exist or is a tolalloc output, a --measured pair
        that names no input
    """
    options = options or RunOptions()
    folder = Path(output) if output is not None and Path(output).suffix.lower() != ".xlsx" \
        else None
    excluded: dict[Path, str] = {}
    if output is not None and folder is None:
        excluded[Path(output)] = "the batch's own summary workbook"
    base_source = None
    if base is not None:
        base_path = Path(base)
        excluded[base_path] = "the base design (--base)"
        base_source = Source(base_path, file_sha256(base_path), "base")
    elif combine:
        raise InputError("--combine builds combinations of supplier sheets on a base design; "
                         "give the base with --base DESIGN.xlsx.")
    inputs, measurement_files, skipped = expand_inputs(paths, excluded=excluded)
    combinations = _combinations(combine, excluded)
    if not inputs and not combinations:
        raise InputError("No workbooks to run: every file given was skipped (" + "; ".join(
            f"{s.path.name}: {s.reason}" for s in skipped) + ")" if skipped else
            "No workbooks were given; name files, folders or glob patterns.")
    every_file = inputs + [m for members in combinations for m in members]
    attached = _attached(every_file, measurement_files, skipped, measured)
    hashes: dict[Path, str] = {}

    def source(path: Path, role: str) -> Source:
        key = path.resolve()
        if key not in hashes:
            try:
                hashes[key] = file_sha256(path)
            except (OSError, InputError):  # not a regular file, or gone
                hashes[key] = ""  # the read fails in the task and says why
        return Source(path, hashes[key], role)

    groups = [[p] for p in inputs] + combinations
    tasks = []
    used: set[str] = set()
    limit = name_max(folder) - LONGEST_ENDING
    batch_seed = options.seed
    for index, members in enumerate(groups):
        role = WORKBOOK if base is None else SUPPLIER
        files = tuple(source(p, role) for p in members)
        measured_sources = tuple((source(m, "measurements"), k) for k, p in enumerate(members)
                                 for m in attached.get(p.resolve(), []))
        parts = ((base_source,) if base_source else ()) + files + tuple(
            s for s, _ in measured_sources)
        content = _content(parts)
        kind = WORKBOOK if base is None else (SUPPLIER if len(members) == 1 else COMBINATION)
        seed, seed_from = _seed(kind, content, batch_seed, base_seed)
        name = "+".join(p.name for p in members)
        stem = output_stem("+".join(p.stem for p in members), used, limit)
        tasks.append(Task(index, name, stem, kind, files, measured_sources, seed,
                          derive_seed(0, content), seed_from))
    return BatchPlan(tuple(tasks), tuple(skipped), base_source, batch_seed)
