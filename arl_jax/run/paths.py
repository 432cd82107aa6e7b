"""Checks on output paths, made before any work starts, that name the path and the real cause."""

from __future__ import annotations

import os
from pathlib import Path


def _first_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _uncreatable(what: str, parent: Path) -> str | None:
    """Why nothing can be made in ``parent`` (made itself if missing), for the message about
    ``what``; None if something can."""
    base = _first_existing(parent)
    if not base.is_dir():
        return f"cannot write {what}: {base} is a file, not a folder"
    if not os.access(base, os.W_OK | os.X_OK):
        return f"cannot write {what}: {base} is {_why_not_writable(base)}"
    return None


def _why_not_writable(path: Path) -> str:
    """ "on a read-only filesystem" or "not writable (permission denied)"."""
    try:
        if os.statvfs(path).f_flag & os.ST_RDONLY:
            return "on a read-only filesystem"
    except OSError:
        pass
    return "not writable (permission denied)"


def unwritable_folder(folder: str | Path) -> str | None:
    """Why ``folder`` could not be made (or written in, if it exists), or None. Creates nothing."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        return f"cannot write the folder {folder}: it is a file"
    return _uncreatable(f"the folder {folder}", folder)


def unwritable_file(path: str | Path) -> str | None:
    """Why a file could not be written at ``path``, or None. Creates nothing."""
    path = Path(path)
    if path.is_dir():
        return f"cannot write {path}: it is a folder"
    if path.exists():
        return None if os.access(path, os.W_OK) else f"cannot write {path}: it is {_why_not_writable(path)}"
    return _uncreatable(str(path), path.parent)
