"""Output files written whole or not at all: a temporary file in the target's folder, flushed to
disk, then renamed over the target (:func:`os.replace` is atomic on POSIX). A kill or a full disk
mid-write leaves the earlier file (or none) and no partial one; a symbolic link at the target is
refused, never written through.

Every report, figure, export and config of a run goes through :func:`atomic_output`; checkpoints
add their own rotation on top (:mod:`~torchrl_compas.io.checkpoint`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def refuse_symlink(path: str | Path) -> Path:
    """``path`` as a :class:`~pathlib.Path`, unless it is a symbolic link (an output written there
    would land wherever the link points, outside the folder it was meant for).

    Raises:
        FileExistsError: ``path`` is a symbolic link (dangling or not).
    """
    path = Path(path)
    if path.is_symlink():
        raise FileExistsError(
            f"{str(path)!r} is a symbolic link (to {os.readlink(path)!r}): outputs are never written through "
            "links. Remove the link, or pick another output folder."
        )
    return path


def disk_full_error(path: str | Path, err: BaseException, need_bytes: int | None = None) -> OSError:
    """The error for a write to ``path`` that failed with ``err``: names the file, the free space on
    its disk and (when known) the space the write needed."""
    path = Path(path)
    folder = next((p for p in (path.parent, *path.parents) if p.exists()), Path("."))
    free = shutil.disk_usage(folder).free
    need = "" if need_bytes is None else f" It needs about {need_bytes / 1e6:.1f} MB;"
    return OSError(
        f"Could not write {str(path)!r} ({err}).{need} {free / 1e6:.1f} MB are free on that disk. Nothing was "
        "left half-written: the earlier file (if any) is intact."
    )


@contextmanager
def atomic_output(path: str | Path, *, need_bytes: int | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; once the block has written it, flush it to disk and
    rename it onto ``path``. On an error (a full disk, a kill, a bug in the writer) the temporary
    file is removed and ``path`` keeps what it held.

    Example: ``with atomic_output(folder / "figure.png") as tmp: image.save(tmp, format="PNG")``.

    Args:
        path: the file to write; its folder is created.
        need_bytes: the write's size, when known, for the full-disk message.

    Raises:
        FileExistsError: ``path`` is a symbolic link.
        OSError: the write failed (the message names the file and the free space).
    """
    path = refuse_symlink(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        refuse_symlink(path)  # planted while the block wrote
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, FileExistsError):
            raise
        raise disk_full_error(path, err, need_bytes) from err
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_output`); returns ``path``."""
    data = text.encode()
    with atomic_output(path, need_bytes=len(data)) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_output`); returns ``path``."""
    with atomic_output(path, need_bytes=len(data)) as tmp:
        tmp.write_bytes(data)
    return Path(path)
