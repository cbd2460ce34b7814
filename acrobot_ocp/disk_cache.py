"""Where the package keeps what it computes once per machine: the on-disk caches.

Two folders are read, in this order:

* the **user cache** (:func:`cache_dir`): ``$ACROBOT_OCP_CACHE``, or ``acrobot_ocp`` under
  ``$XDG_CACHE_HOME`` or ``~/.cache``. Everything computed at run time is written here: the
  symbolic derivation, the printed lambdify sources and the compiled C libraries;
* the **prebuilt cache** (:func:`prebuilt_dir`), read-only: the same files, made when the
  wheel was built (``hatch_build.py`` runs :mod:`acrobot_ocp.prebuild`) and installed inside
  the package, so that a first run on a new machine compiles nothing.

Every entry is named by a hash of what it depends on (the sources, the library versions, the
optimisation flag, the platform), so an entry of another version or platform is simply not
found, and is made again in the user cache; so is a prebuilt library that does not load on
this machine. A prebuilt library needs no compiler where it is installed.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import tempfile
from pathlib import Path

__all__ = [
    "cache_dir",
    "find_cached",
    "load_entry",
    "prebuilt_dir",
    "read_entry",
    "store_entry",
]

#: The package folder the wheel's build hook fills (see ``hatch_build.py``).
PREBUILT_FOLDER = "_prebuilt"


def cache_dir() -> Path:
    """Directory of the user cache (``$ACROBOT_OCP_CACHE`` or ``~/.cache/acrobot_ocp``)."""
    env = os.environ.get("ACROBOT_OCP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "acrobot_ocp"


def prebuilt_dir() -> Path | None:
    """Directory of the prebuilt cache, or ``None`` when there is none.

    ``$ACROBOT_OCP_PREBUILT`` names another folder (an empty value: none, which is what a
    benchmark of the first run without it sets); by default it is the package's own
    ``_prebuilt`` folder, present in an installed wheel whose build could compile.
    """
    env = os.environ.get("ACROBOT_OCP_PREBUILT")
    if env is not None:
        return Path(env) if env else None
    folder = Path(__file__).resolve().parent / PREBUILT_FOLDER
    return folder if folder.is_dir() else None


def _folders() -> list[Path]:
    """The folders read, in order: the user cache, then the prebuilt cache if there is one."""
    prebuilt = prebuilt_dir()
    return [cache_dir()] if prebuilt is None else [cache_dir(), prebuilt]


def find_cached(name: str) -> Path | None:
    """The first existing file ``name`` in the user cache, then the prebuilt cache."""
    return next((f / name for f in _folders() if (f / name).is_file()), None)


def load_entry(path: Path, key: str) -> object | None:
    """The value stored by :func:`store_entry` under ``key``, or ``None`` when the file is
    missing, damaged, or holds another key: a cache entry is used only when it checks out."""
    try:
        data = path.read_bytes()
        digest, payload = data[:32], data[32:]
        if hashlib.sha256(payload).digest() != digest:
            return None
        stored_key, value = pickle.loads(payload)
    except Exception:  # any damage (truncated, unreadable, foreign pickle) means: rebuild
        return None
    return value if stored_key == key else None


def read_entry(name: str, key: str) -> object | None:
    """The entry ``name`` under ``key`` from the user cache, else from the prebuilt cache."""
    for folder in _folders():
        value = load_entry(folder / name, key)
        if value is not None:
            return value
    return None


def store_entry(path: Path, key: str, value: object) -> None:
    """Write ``value`` under ``key`` atomically (a reader sees the old file or the new one,
    never half of one); a cache that cannot be written is skipped silently."""
    payload = pickle.dumps((key, value), protocol=pickle.HIGHEST_PROTOCOL)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as handle:
            handle.write(hashlib.sha256(payload).digest() + payload)
        os.replace(tmp, path)
    except OSError:  # a read-only or full cache directory: the next run derives again
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
