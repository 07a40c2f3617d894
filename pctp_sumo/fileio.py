"""Writing files so that a reader never sees half of one, and output folders checked before use.

``atomic_write`` / ``atomic_path`` write to a hidden temporary name beside the target and rename it
over the target only once complete (``os.replace`` is atomic on one file system); on any failure the
temporary file is removed, so an interrupted or failed write leaves the old file (or none), never a
partial one and never a stray temporary file.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
from collections.abc import Iterator
from pathlib import Path

from pctp_sumo.errors import PctpError

_DISK_FULL = {errno.ENOSPC, errno.EDQUOT}


CACHE_ENV = "PCTP_SUMO_CACHE"


def cache_env() -> Path | None:
    """``$PCTP_SUMO_CACHE`` as a path, None when unset; set but empty (which would put the cache in
    the current folder) raises PctpError."""
    value = os.environ.get(CACHE_ENV)
    if value is None:
        return None
    if not value.strip():
        raise PctpError(f"{CACHE_ENV} is set but empty; unset it or give it a folder")
    return Path(value).expanduser()


def cache_dir() -> Path:
    """The per-user cache outside any checkout: ``$PCTP_SUMO_CACHE``, default ``~/.cache/pctp-sumo``
    (built networks, map archives, sweep runs)."""
    return cache_env() or Path.home() / ".cache" / "pctp-sumo"


def is_disk_full(e: BaseException) -> bool:
    """True for 'no space left' / 'quota exceeded', also when a library (pyarrow) lost the errno."""
    if not isinstance(e, OSError):
        return False
    return e.errno in _DISK_FULL or "No space left on device" in str(e) or "Disk quota exceeded" in str(e)


def _tmp_name(path: Path, suffix: str = "") -> Path:
    # The pid keeps two processes writing the same target from sharing one temporary file.
    return path.with_name(f".{path.name}.tmp-{os.getpid()}{suffix}")


@contextlib.contextmanager
def atomic_path(path: str | Path, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s content to; renamed over ``path`` on success,
    removed on failure. ``keep_suffix``: the temporary name ends in ``path``'s suffix (for writers
    that pick the format from it, such as matplotlib's ``savefig``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path, path.suffix if keep_suffix else "")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def atomic_write(path: str | Path, data: bytes | str, fsync: bool = False) -> Path:
    """Write ``data`` (str as UTF-8) to ``path`` atomically; ``fsync`` flushes it to the disk first
    (for checkpoints, which must survive a power cut)."""
    path = Path(path)
    raw = data.encode() if isinstance(data, str) else data
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(raw)
        if fsync:
            f.flush()
            os.fsync(f.fileno())
    return path


def writable_dir(path: str | Path, what: str = "output folder", create: bool = True) -> Path:
    """Check that files can be written in folder ``path``, creating it if ``create``; PctpError naming
    it (a file in the way, a read-only folder, no permission) otherwise. Without ``create`` nothing
    is left behind: the nearest existing folder above ``path`` is probed instead."""
    path = Path(path)
    probe_dir = path
    while not probe_dir.exists() and not create and probe_dir != probe_dir.parent:
        probe_dir = probe_dir.parent
    if probe_dir.exists() and not probe_dir.is_dir():
        where = "" if probe_dir == path else f" ({probe_dir} is a file)"
        raise PctpError(f"{what} {path} is not a folder{where}")
    try:
        if create:
            path.mkdir(parents=True, exist_ok=True)
        probe = probe_dir / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise PctpError(f"{what} {path} is not writable: {e.strerror or e}") from None
    return path


def writable_file(path: str | Path, what: str = "output file") -> Path:
    """Check that ``path`` can be written as a file: not a folder, its folder writable."""
    path = Path(path)
    if path.is_dir():
        raise PctpError(f"{what} {path} is a folder; give a file path")
    writable_dir(path.parent, f"folder of {what} {path.name!r},", create=False)
    return path


def read_text(path: str | Path, what: str, missing: str = "file not found") -> str:
    """A whole UTF-8 text file; a folder, a missing, unreadable or binary file raises PctpError naming
    it, with ``what`` saying what the file should have been (e.g. "a TOML file", "a run's config.json")."""
    path = Path(path)
    if path.is_dir():
        raise PctpError(f"{path}: is a folder, not {what}")
    try:
        return path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise PctpError(f"{path}: {missing}") from None
    except OSError as e:
        raise PctpError(f"{path}: cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise PctpError(f"{path}: not a text file (not UTF-8); not {what}") from None


def no_symlink(path: str | Path, what: str = "output") -> Path:
    """``path`` itself, refused (PctpError) if it is a symbolic link: an output is never written,
    replaced or removed through a link, which could point anywhere outside the output folder."""
    path = Path(path)
    if path.is_symlink():
        raise PctpError(
            f"{what} {path} is a symbolic link; give a real folder (nothing is written through links)"
        )
    return path


OWNED_MARKER = ".pctp-sumo-owned"


def check_owned_dir(path: str | Path, what: str, legacy: frozenset[str] = frozenset()) -> Path:
    """Check that folder ``path`` may be (re)written by ``replace_owned_dir``: it is missing, empty, or
    holds only the files a previous ``replace_owned_dir`` listed in its ``OWNED_MARKER`` (or only names
    in ``legacy``, what the same command wrote before it kept a marker). Anything else, a symbolic link
    included, raises PctpError: a user's folder is never emptied to make room."""
    path = no_symlink(path, what)
    if not path.exists():
        return path
    if not path.is_dir():
        raise PctpError(f"{what} {path} is a file, not a folder")
    entries = {p.name for p in path.iterdir()}
    if entries and not entries <= _owned_names(path) | {OWNED_MARKER} and not entries <= legacy:
        raise PctpError(f"{what} {path} holds files this command did not write; give a new or empty folder")
    return path


def _owned_names(path: Path) -> set[str]:
    try:
        names = json.loads((path / OWNED_MARKER).read_text())
    except (OSError, ValueError):
        return set()
    ok = isinstance(names, list) and all(isinstance(n, str) and n and "/" not in n for n in names)
    return set(names) if ok else set()


def replace_owned_dir(path: str | Path, tmp: Path) -> Path:
    """Move the finished folder ``tmp`` (files only, written by the caller) to ``path``, after
    ``check_owned_dir(path)`` passed: the old files that the old marker lists are removed one by one
    (never a whole tree), and ``tmp`` gets a marker listing its own files first."""
    path = Path(path)
    names = sorted(p.name for p in tmp.iterdir() if p.name != OWNED_MARKER)
    (tmp / OWNED_MARKER).write_text(json.dumps(names))
    if path.exists():
        for p in path.iterdir():  # check_owned_dir made sure each is ours
            if p.is_dir() and not p.is_symlink():
                raise PctpError(f"{path}: holds a folder {p.name}, which this command never writes")
            p.unlink()
        path.rmdir()
    os.replace(tmp, path)
    return path
