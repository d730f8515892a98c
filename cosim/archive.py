"""Extracting untrusted archives (.ssp, .fmu) without surprises.

Every member is checked before anything is written: no absolute path, no ``..`` component, no
symbolic link, no device or other special file, and the declared uncompressed size of the whole
archive stays below a limit. zipfile itself would silently rewrite ``../x`` to ``x``; a refused
archive here is an error that names the file and the member.
"""

from __future__ import annotations

import stat
import zipfile
from pathlib import Path, PurePosixPath

MAX_TOTAL_BYTES = 2 * 1024**3  # 2 GiB unpacked
MAX_MEMBERS = 100_000


class ArchiveError(ValueError):
    """An archive that is not a zip, or whose contents would escape or explode."""


def check_members(path: Path, zf: zipfile.ZipFile, max_total: int = MAX_TOTAL_BYTES) -> None:
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise ArchiveError(f"{path}: {len(infos)} members (limit {MAX_MEMBERS})")
    total = 0
    for info in infos:
        name = info.filename
        pure = PurePosixPath(name.replace("\\", "/"))
        if pure.is_absolute() or (len(name) > 1 and name[1] == ":"):
            raise ArchiveError(f"{path}: member {name!r} has an absolute path")
        if ".." in pure.parts:
            raise ArchiveError(f"{path}: member {name!r} would land outside the extraction folder")
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise ArchiveError(f"{path}: member {name!r} is a symbolic link")
        if stat.S_IFMT(mode) not in (0, stat.S_IFREG, stat.S_IFDIR):  # 0: writers that set no type
            raise ArchiveError(f"{path}: member {name!r} is not a regular file")
        total += info.file_size
        if total > max_total:
            raise ArchiveError(f"{path}: unpacks to more than {max_total} bytes")


def safe_extract(path, dest, max_total: int = MAX_TOTAL_BYTES) -> Path:
    """Extract ``path`` into the existing folder ``dest`` after checking every member."""
    path, dest = Path(path), Path(dest)
    if not zipfile.is_zipfile(path):
        raise ArchiveError(f"{path}: not a zip archive")
    with zipfile.ZipFile(path) as zf:
        check_members(path, zf, max_total)
        zf.extractall(dest)
    return dest
