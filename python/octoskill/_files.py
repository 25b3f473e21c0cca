"""Writing files safely: through a temporary file, never half-written.

Everything octoskill writes (recordings, models, figures, the report,
``metrics.json``) goes through :func:`replacing`: the content is written to a
temporary name in the destination's directory and moved into place in one
step, so an interrupted write leaves the old file (or nothing) behind, and
files get the permissions the umask gives any new file.
"""

from __future__ import annotations

import errno
import os
import secrets
from contextlib import contextmanager
from pathlib import Path

__all__ = ["replacing", "atomic_write", "atomic_savefig"]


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
