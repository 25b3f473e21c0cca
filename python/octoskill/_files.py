"""Writing files safely: through a temporary file or directory, never half-written.

Everything octoskill writes (recordings, models, figures, the report,
``metrics.json``) goes through :func:`replacing`: the content is written to a
temporary name in the destination's directory and moved into place in one
step, so an interrupted write leaves the old file (or nothing) behind, and
files get the permissions the umask gives any new file.

A command that writes a directory (``octoskill demo``, ``octoskill plot``)
writes it whole into a temporary directory beside it
(:func:`output_directory`), which becomes the output in one move at the very
end; an interrupt removes it, so the output is complete or absent. While
:func:`sigterm_raises` is active, SIGTERM raises :class:`Terminated` as
Ctrl-C raises ``KeyboardInterrupt``, so that the same clean-up runs for both.
"""

from __future__ import annotations

import ctypes
import errno
import os
import secrets
import shutil
import signal
import stat
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

__all__ = ["replacing", "atomic_write", "atomic_savefig", "output_directory", "check_out_dir",
           "sigterm_raises", "signals_deferred", "Terminated"]


class Terminated(BaseException):
    """SIGTERM arrived (raised by the handler of :func:`sigterm_raises`).

    A ``BaseException``, as ``KeyboardInterrupt`` is, so that ``except
    Exception`` clauses let it through to the clean-up and to the command line,
    which exits with 143 (128 + SIGTERM).
    """


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def sigterm_raises():
    """While active, SIGTERM raises :class:`Terminated` in the main thread.

    Python's default for SIGTERM is to die at once, skipping every ``finally``
    (temporary files stay behind). Only the main thread can set handlers;
    elsewhere this does nothing.
    """
    if not _in_main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def signals_deferred():
    """Hold SIGINT and SIGTERM until a few steps that belong together are done.

    A signal that arrives meanwhile is raised again at the end, so its usual
    handler (``KeyboardInterrupt``, :class:`Terminated`) runs then. Python runs
    signal handlers in the main thread only, whichever thread the operating
    system woke, so swapping the handlers defers them; blocking the signal in
    this thread would not.
    """
    if not _in_main_thread():
        yield
        return
    pending = []

    def hold(signum, frame):
        pending.append(signum)

    previous = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if pending:
            signal.raise_signal(pending[0])


@contextmanager
def replacing(path, *, overwrite: bool = True):
    """Yield a temporary path next to ``path``; on success move it onto ``path``.

    With ``overwrite=False`` an existing ``path`` (even one that appears
    while writing) raises ``FileExistsError`` and is left untouched.
    """
    path = Path(path)
    if not overwrite and os.path.lexists(path):
        raise FileExistsError(errno.EEXIST, "file exists (pass overwrite=True to replace it)", str(path))
    if not path.parent.is_dir():
        raise FileNotFoundError(errno.ENOENT, "directory not found", str(path.parent))
    # Keep the suffix: some writers (Pillow) choose the format by it.
    tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp{path.suffix}"
    try:
        yield tmp
        if overwrite:
            os.replace(tmp, path)
        else:
            _move_no_clobber(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)


def _move_no_clobber(tmp: Path, path: Path) -> None:
    """Move ``tmp`` to ``path`` unless ``path`` appeared meanwhile."""
    try:
        # A hard link fails if the target exists, closing the race between the
        # existence check and the move; the temporary name is removed after.
        os.link(tmp, path)
    except FileExistsError:
        raise FileExistsError(errno.EEXIST, "file exists (pass overwrite=True to replace it)",
                              str(path)) from None
    except OSError:
        # File systems without hard links: fall back to check-then-replace.
        if os.path.lexists(path):
            raise FileExistsError(errno.EEXIST, "file exists (pass overwrite=True to replace it)",
                                  str(path)) from None
        os.replace(tmp, path)


def atomic_write(path, data, *, overwrite: bool = True) -> Path:
    """Write ``data`` (bytes or str, or a callable taking a binary file) to ``path``."""
    with replacing(path, overwrite=overwrite) as tmp:
        with open(tmp, "xb") as fh:
            if callable(data):
                data(fh)
            else:
                fh.write(data.encode("utf-8") if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(path)


def atomic_savefig(fig, path, dpi: int) -> Path:
    """Save a matplotlib figure to ``path`` (format from the suffix), then close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    try:
        return atomic_write(path, lambda fh: fig.savefig(fh, dpi=dpi, format=path.suffix.lstrip(".") or "png"))
    finally:
        plt.close(fig)


# ---------------------------------------------------------------------------
# Output directories


def check_out_dir(out, force: bool, *, what: str = "--out") -> Path:
    """An output directory: refused if it is a file, or non-empty without ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{what} {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ValueError(f"{what} {out} is not empty; use --force to write into it")
    return out


@contextmanager
def output_directory(out, *, force: bool = False, what: str = "--out"):
    """Yield a new, empty temporary directory beside ``out``; on success it becomes ``out``.

    Parameters
    ----------
    out : path
        The output directory. If it exists it must be a directory, and empty
        unless ``force``.
    force : bool
        Replace a non-empty ``out``: what this run wrote replaces the files of
        the same names, and every other entry in ``out`` (a user's own files
        and folders) is kept.
    what : str
        How error messages name ``out``.

    Notes
    -----
    Nothing in ``out`` changes until the block has finished. Then, if ``out``
    does not exist, the temporary directory is renamed to it. If it does, the
    entries of ``out`` that this run did not write are hard-linked into the
    temporary directory and the two directories are exchanged in one atomic
    step (Linux ``renameat2(RENAME_EXCHANGE)``; elsewhere two renames, with
    signals held in between); the old directory, now holding only the
    replaced files and the extra links, is then removed. Where hard links
    are not possible, the new files are moved into ``out`` one by one, each
    in one step. If the block raises (``KeyboardInterrupt``,
    :class:`Terminated`, any error), the temporary directory and any parent
    directories created for it are removed, and ``out`` is as it was.
    """
    out = check_out_dir(out, force, what=what)
    # Write into the directory a symbolic link names, keeping the link.
    target = Path(os.path.realpath(out)) if out.is_symlink() else out.absolute()
    created = []
    for parent in reversed(target.parents):
        if not parent.exists():
            created.append(parent)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        # mkdtemp makes a private (0700) directory; the output gets the mode
        # of the directory it replaces, or what the umask gives a new one.
        os.chmod(tmp, stat.S_IMODE(target.stat().st_mode) if target.is_dir() else 0o777 & ~_umask())
        yield tmp
        with signals_deferred():
            _commit(tmp, target, force, what)
    except BaseException:
        with signals_deferred():
            shutil.rmtree(tmp, ignore_errors=True)
            for parent in reversed(created):
                try:
                    parent.rmdir()
                except OSError:
                    break
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _commit(tmp: Path, target: Path, force: bool, what: str) -> None:
    """Make the finished ``tmp`` the output ``target`` (see :func:`output_directory`)."""
    if not os.path.lexists(target):
        try:
            os.rename(tmp, target)
        except OSError as exc:  # it appeared meanwhile, not as an empty directory
            raise FileExistsError(errno.EEXIST, f"{what} appeared while writing; nothing replaced",
                                  str(target)) from exc
        return
    check_out_dir(target, force, what=what)  # it may have changed meanwhile
    mine = set(os.listdir(tmp))
    try:
        for name in os.listdir(target):
            if name not in mine:
                _link_tree(target / name, tmp / name)
        old = _exchange(tmp, target)
    except OSError:
        # No hard links or no exchange here (a mount point, another file
        # system inside, no support): nothing has changed in ``target``; move
        # the new files in one by one instead, each move atomic.
        for name in mine:
            os.replace(tmp / name, target / name)
        shutil.rmtree(tmp, ignore_errors=True)
        return
    # An entry that appeared in the old directory after the links were made
    # is moved over rather than removed with it.
    for name in set(os.listdir(old)) - set(os.listdir(target)):
        os.rename(old / name, target / name)
    shutil.rmtree(old, ignore_errors=True)


def _link_tree(src: Path, dst: Path) -> None:
    """Hard-link ``src`` (a file, a symbolic link or a directory tree) as ``dst``."""
    if src.is_dir() and not src.is_symlink():
        os.mkdir(dst)
        shutil.copystat(src, dst)
        for name in os.listdir(src):
            _link_tree(src / name, dst / name)
    else:
        os.link(src, dst, follow_symlinks=False)


def _exchange(new: Path, target: Path) -> Path:
    """Put directory ``new`` at ``target``; return where the old ``target`` now is."""
    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError, TypeError):  # not Linux, or a C library without it
        renameat2 = None
    if renameat2 is not None:
        at_fdcwd, rename_exchange = -100, 2
        if renameat2(at_fdcwd, os.fsencode(new), at_fdcwd, os.fsencode(target), rename_exchange) == 0:
            return new
        err = ctypes.get_errno()
        if err not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
            raise OSError(err, os.strerror(err), str(target))
    # No atomic exchange here: two renames, rolled back if the second fails.
    old = target.parent / f".{target.name}.{secrets.token_hex(6)}.old"
    os.rename(target, old)
    try:
        os.rename(new, target)
    except BaseException:
        os.rename(old, target)
        raise
    return old
