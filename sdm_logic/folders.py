"""Output folders written all at once, or not at all.

Every command that writes a folder (``sdm run``, ``sdm phantom``, ``sdm demo``,
``sdm validate``, ``sdm dicom``) fills it through :func:`atomic_output_dir`: a
hidden temporary sibling ``.<name>.tmp-*`` is renamed to the destination when
writing succeeded, so an error or an interrupt mid-write leaves no half-written
folder, and an existing non-empty folder is replaced only with ``force``
(``--force``).  ``sdm batch`` writes each study folder the same way with
``force`` (a rerun replaces a study it analyses again); its top folder collects
the studies across reruns.  The module imports no VTK.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputError

__all__ = ["atomic_output_dir"]


def _missing_ancestors(path: Path) -> list[Path]:
    missing = []
    while not path.exists():
        missing.append(path)
        path = path.parent
    return missing


@contextlib.contextmanager
def atomic_output_dir(dest: str | os.PathLike, *, force: bool = False) -> Iterator[Path]:
    """Fill an output folder all at once, or not at all.

    Yields a temporary folder next to ``dest``; when the ``with`` block ends
    normally it is renamed to ``dest`` (replacing an existing ``dest`` only if
    it is empty or ``force``).  If the block raises (including
    ``KeyboardInterrupt``), the temporary folder and any parent folders created
    for it are removed and ``dest`` is left as it was.

    Parameters
    ----------
    dest : path
        Output folder.
    force : bool, default False
        Replace a non-empty ``dest``.

    Yields
    ------
    Path
        The temporary folder to write into.

    Raises
    ------
    OutputError
        If ``dest`` is a file, a non-empty folder without ``force``, or its
        parent cannot be written.
    """
    dest = Path(dest).absolute()
    if dest.exists() and not dest.is_dir():
        raise OutputError(f"output {dest} is a file; choose a folder name")
    if dest.is_dir() and any(dest.iterdir()) and not force:
        raise OutputError(
            f"output folder {dest} exists and is not empty; use --force to replace it"
        )
    created = _missing_ancestors(dest.parent)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.tmp-", dir=dest.parent))
    except OSError as exc:
        _remove_empty(created)
        raise OutputError(
            f"cannot write next to {dest}: {exc.strerror}; choose another --out"
        ) from exc
    try:
        yield tmp
        if dest.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=dest.parent))
            dest.rename(old / dest.name)
            tmp.rename(dest)
            shutil.rmtree(old)
        else:
            tmp.rename(dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        _remove_empty(created)
        raise


def _remove_empty(folders: list[Path]) -> None:
    for folder in folders:  # deepest first
        with contextlib.suppress(OSError):
            folder.rmdir()
