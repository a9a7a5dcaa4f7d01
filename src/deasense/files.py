"""Files written whole or not at all, and folders one process at a time (standard library only).

Every layer writes through these, so a file the project leaves behind is either complete
or absent, never half-written:

* :func:`atomic_open` / :func:`atomic_write` / :func:`atomic_path`: the data go to a hidden
  temporary file in the target's own folder (``.<name>.<random>.part<suffix>``; the same
  file system, so the rename is atomic), which is flushed, fsynced and renamed onto the
  target only when complete.  An exception, Ctrl-C or a kill before that leaves the old
  target untouched (and, after a kill, at most the hidden temporary file).  The new file's
  mode follows the umask like a file made by ``open(path, "w")`` (``tempfile.mkstemp``
  alone would give 0600).
* :func:`lock_folder`: an advisory lock (``fcntl.flock`` on ``<folder>/.lock``) held while
  a run writes into a folder; a second process asking for it gets :class:`FolderInUse`
  at once.  The kernel drops the lock when its process ends, even by SIGKILL, so a killed
  run never leaves a stale lock behind.
"""
from __future__ import annotations

import contextlib
import errno
import os
import secrets
import time

__all__ = ["atomic_open", "atomic_write", "atomic_path", "file_mode", "lock_file", "lock_folder", "FolderInUse"]

LOCK_NAME = ".lock"


def _umask() -> int:
    """The process's umask, read without changing it where the system allows."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)   # the portable way: set and restore (not thread-safe, rare)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode ``open(path, "w")`` would give a new file: 0666 less the umask."""
    return 0o666 & ~_umask()


def _temporary(path: str) -> tuple[int, str]:
    folder, name = os.path.split(os.path.abspath(path))
    suffix = os.path.splitext(name)[1]   # tools that infer the format from the name keep it
    for _ in range(100):
        tmp = os.path.join(folder, f".{name}.{secrets.token_hex(4)}.part{suffix}")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         0o600)
        except FileExistsError:
            continue
        return fd, tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name", path)


def _commit(tmp: str, path: str, fd: int | None = None) -> None:
    mode = file_mode()
    if fd is not None:
        os.fsync(fd)
        with contextlib.suppress(OSError):
            os.fchmod(fd, mode)
    else:
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        with contextlib.suppress(OSError):
            os.chmod(tmp, mode)
    os.replace(tmp, path)


@contextlib.contextmanager
def atomic_open(path, mode: str = "wb", **kwargs):
    """``open(path, mode)`` that becomes ``path`` only when the ``with`` block ends normally.

    ``mode`` is ``"w"``/``"wb"`` (``"x"`` modes refuse an existing target first);
    ``kwargs`` go to :func:`open` (``encoding``, ``newline``).  On any exception the
    temporary file is removed and the target keeps its old content.
    """
    if mode.replace("b", "").replace("t", "") not in ("w", "x"):
        raise ValueError(f"atomic_open: mode {mode!r} is not a write mode ('w', 'wb', 'x', 'xb')")
    path = os.fspath(path)
    if "x" in mode and os.path.exists(path):
        raise FileExistsError(errno.EEXIST, "file exists", path)
    fd, tmp = _temporary(path)
    try:
        with open(fd, mode.replace("x", "w"), **kwargs) as f:
            yield f
            f.flush()
            _commit(tmp, path, f.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write(path, data) -> None:
    """Write ``data`` (bytes, or str as UTF-8) to ``path`` whole or not at all."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    with atomic_open(path, "wb") as f:
        f.write(data)


@contextlib.contextmanager
def atomic_path(path):
    """A temporary path beside ``path`` (same suffix) for writers that want a file name
    (``zipfile.ZipFile``, ``Figure.savefig``); renamed onto ``path`` when the block ends
    normally, removed otherwise."""
    path = os.fspath(path)
    fd, tmp = _temporary(path)
    os.close(fd)
    try:
        yield tmp
        _commit(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class FolderInUse(OSError):
    """Another process holds the folder's lock (one-line message naming the folder and pid)."""

    def __str__(self) -> str:           # the message alone, without "[Errno 16]"
        return self.strerror or super().__str__()


@contextlib.contextmanager
def lock_folder(folder, what: str = "run"):
    """Hold ``<folder>/.lock`` (created, with the folder, if missing) while the block runs.

    Raises
    ------
    FolderInUse
        another process holds it; the message names the folder and that process.
    """
    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    lock = os.path.join(folder, LOCK_NAME)
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, file_mode())
    try:
        if not lock_file(fd):
            try:
                holder = os.pread(fd, 200, 0).decode("utf-8", "replace").split()
            except OSError:
                holder = []
            who = f" (pid {holder[0]}, since {' '.join(holder[1:3])})" if holder else ""
            raise FolderInUse(errno.EBUSY, f"{folder} is in use by another {what}{who}: wait "
                                           f"for it to end or choose another folder")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode(), 0)
        try:
            yield folder
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
    finally:
        os.close(fd)   # closing the descriptor releases the lock


def lock_file(fd: int) -> bool:
    """Take the exclusive lock of an open file without waiting; False if another holds it.

    Released when the descriptor is closed or its process ends (even by SIGKILL)."""
    try:
        import fcntl
    except ImportError:          # Windows
        import msvcrt
        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
            return True
        except OSError:
            return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
