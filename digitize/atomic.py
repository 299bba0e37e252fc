"""Write files and folders under a temporary name, then rename: never a half-written output."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from digitize.errors import OutputError


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file next to `path`; on success rename it to `path`, on error delete it."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror}") from exc
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.chmod(tmp, 0o644)
        try:
            os.replace(tmp, path)
        except OSError as exc:   # `path` is a folder, say
            raise OutputError(f"{path}: cannot write: {exc.strerror}") from exc
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_open(path, "w") as f:
        f.write(text)


def temporary_dir_for(path: str | os.PathLike) -> Path:
    """A fresh temporary folder next to `path`, to be moved into place by `replace_dir`."""
    path = Path(path)
    try:
        return Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror}") from exc


def replace_dir(tmp: Path, path: str | os.PathLike) -> None:
    """Move the finished folder `tmp` to `path`, replacing what was there."""
    path = Path(path)
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)


def ensure_output_dir(path: str | os.PathLike) -> Path:
    """Create `path` (and parents) and check that it is a writable folder."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create output folder: {exc.strerror}") from exc
    if not path.is_dir():
        raise OutputError(f"{path}: not a folder")
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: output folder is not writable")
    return path


def discard_if_empty(path: Path, existed: bool) -> None:
    """Remove the output folder `path` if the failed run made it (`existed` False) and left it
    empty: a run that stops on bad input leaves nothing behind."""
    if not existed:
        with contextlib.suppress(OSError):   # not empty, or gone already
            path.rmdir()


@contextlib.contextmanager
def parent_folders(*paths: str | os.PathLike | None) -> Iterator[None]:
    """Create the missing folders above each of `paths` (files to be written; None for none),
    as `mission --out` creates its folder; if the block fails, remove those it created that
    are still empty."""
    made: list[Path] = []
    try:
        for path in paths:
            if path is None:
                continue
            for folder in reversed(Path(path).parents):
                if folder.is_dir():
                    continue
                if folder.exists():
                    raise OutputError(f"{path}: cannot write: {folder} is not a folder")
                try:
                    folder.mkdir()
                except OSError as exc:
                    raise OutputError(f"{path}: cannot create its folder {folder}: "
                                      f"{exc.strerror}") from exc
                made.append(folder)
        yield
    except BaseException:
        for folder in reversed(made):
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


def check_writable(path: str | os.PathLike) -> Path:
    """That a file can be written at `path` (its folder exists and is writable, and it is not
    a folder itself): checked before a long run that would write it at the end."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, not a file")
    parent = path.parent
    if not parent.is_dir():
        raise OutputError(f"{path}: cannot write: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{path}: cannot write: {parent} is not writable")
    return path
