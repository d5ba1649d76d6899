"""JAX's persistent compilation cache, set up for jaxpbr's programs.

JAX can save every program it compiles (an XLA executable) in a directory and, in a
later process that traces the same program, load it instead of compiling it again.
An entry is found only under the same key: the program, the JAX and jaxlib
versions, the backend and devices, and the compiler flags (``XLA_FLAGS``), so an
upgrade or a change of flags starts new entries beside the old ones. A render
compiles about a hundred programs, from milliseconds to tens of seconds each on
CPU; with the cache, a second run of the same command compiles almost nothing
(``docs/compilation_cache.md`` has the measurements and a recipe for test suites).

Conventions:

- Nothing here runs on import: ``import jaxpbr`` leaves JAX's configuration as it
  was. :func:`enable_compilation_cache` changes it, for the whole process, when it
  is called; ``python -m jaxpbr render`` calls it unless told not to.
- The cache is trusted. JAX runs what it loads from there, so the directory must not
  be writable by anyone you would not let run code as you.
- A bad entry never changes a result. When an entry cannot be read (a truncated or
  overwritten file, an executable that does not deserialise), JAX catches the error,
  issues a ``UserWarning`` starting "Error reading persistent compilation cache
  entry", and compiles the program as if the entry were missing. JAX does not
  replace the bad file, so the warning comes back in every process until the cache
  is cleared (delete the directory; it is rebuilt on the next run). With JAX's
  ``jax_raise_persistent_cache_errors`` option on, the error is raised instead.
- Entries are never evicted (eviction needs the ``filelock`` package, which jaxpbr
  does not depend on), so the directory grows with every new program, JAX version
  and flag set; clearing it is always safe.
"""

from __future__ import annotations

import math
import os
import tempfile
import warnings
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache

__all__ = [
    "MIN_COMPILE_TIME_SECS",
    "default_cache_dir",
    "enable_compilation_cache",
]

#: The compile time, in seconds, from which a program is written to the cache:
#: every program. On the 2-core CPU machine an entry of a small program took about
#: 1.5 ms to write and a few ms to load, against 10-100 ms to compile it, and the
#: hundred small programs of a render added up to seconds; JAX's own default (1 s)
#: cached only the four largest. A threshold near the typical compile time would
#: also make the cache's contents depend on the machine's load.
MIN_COMPILE_TIME_SECS = 0.0

# JAX's value of ``jax_persistent_cache_min_entry_size_bytes`` that turns the size
# limit off and keeps JAX from replacing it with a file-system specific minimum:
# jaxpbr's smallest entries are a few kB, as worth keeping as the large ones.
_NO_MINIMUM_ENTRY_SIZE = -1

# The directory under the user's cache directory that holds jaxpbr's cache.
_CACHE_SUBDIR = ("jaxpbr", "jax")

# The prefix of the empty file that checks that the directory can be written to.
_PROBE_PREFIX = ".jaxpbr-write-test-"


def default_cache_dir() -> Path:
    """The directory the compilation cache uses when no other is given.

    This is ``$XDG_CACHE_HOME/jaxpbr/jax``, or ``~/.cache/jaxpbr/jax`` when
    ``XDG_CACHE_HOME`` is unset, empty or not an absolute path (as the XDG Base
    Directory Specification asks). Nothing is created.

    Returns:
        The absolute path of the directory.

    References:
        XDG Base Directory Specification, version 0.8 (2021),
        https://specifications.freedesktop.org/basedir-spec/latest/

    Examples:
        >>> default_cache_dir().parts[-2:]
        ('jaxpbr', 'jax')
    """
    base = os.environ.get("XDG_CACHE_HOME", "")
    root = Path(base) if os.path.isabs(base) else Path.home() / ".cache"
    return root.joinpath(*_CACHE_SUBDIR)


def _unusable(directory: Path) -> str | None:
    """Why ``directory`` cannot hold the cache, or None when it can (it is created)."""
    if directory.exists() and not directory.is_dir():
        return "it exists and is not a directory"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        descriptor, probe = tempfile.mkstemp(prefix=_PROBE_PREFIX, dir=directory)
        os.close(descriptor)
        os.unlink(probe)
    except OSError as error:
        return error.strerror or str(error)
    return None


def enable_compilation_cache(
    *,
    path: str | os.PathLike[str] | None = None,
    min_compile_time_secs: float = MIN_COMPILE_TIME_SECS,
) -> Path | None:
    """Turns on JAX's persistent compilation cache in a directory.

    Sets JAX's ``jax_compilation_cache_dir`` to the directory, caches programs that
    took at least ``min_compile_time_secs`` to compile whatever the size of their
    entry, and drops any cache JAX had opened before, so that the next compilation
    reads and writes the new directory. It may be called at any time: programs
    compiled earlier in the process stay compiled, and later ones use the cache. The
    setting is global to the process and stays until changed.

    The directory is created if needed and checked by writing a file into it. When
    it cannot be created or written (a path under a regular file, a read-only file
    system, no permission), one ``UserWarning`` names it and the reason, JAX's
    configuration is left as it was and the program runs on without the cache. When
    JAX's own switch ``jax_enable_compilation_cache`` is off (for instance
    ``JAX_ENABLE_COMPILATION_CACHE=false``), it wins: nothing is changed.

    Args:
        path: The cache directory, local (``~`` is expanded; a relative path is
            taken from the current directory). ``None`` for
            :func:`default_cache_dir`.
        min_compile_time_secs: Programs that compiled faster than this, in seconds,
            are not written to the cache (``>= 0``).

    Returns:
        The absolute path of the cache directory, or None when the cache was not
        enabled (the directory is unusable, or JAX's switch is off).

    Raises:
        ValueError: If ``min_compile_time_secs`` is negative or not finite, or
            ``path`` is empty or a URL.

    Examples:
        Called once, early in a script (not run here: it changes JAX's configuration
        for the rest of the process):

        >>> import jaxpbr
        >>> jaxpbr.enable_compilation_cache(path="/tmp/cache")  # doctest: +SKIP
        PosixPath('/tmp/cache')

        Bad arguments are rejected before anything changes:

        >>> enable_compilation_cache(min_compile_time_secs=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: min_compile_time_secs must be a finite number >= 0, got -1.0
    """
    if not (math.isfinite(min_compile_time_secs) and min_compile_time_secs >= 0):
        raise ValueError(
            "min_compile_time_secs must be a finite number >= 0, got "
            f"{min_compile_time_secs!r}"
        )
    if path is None:
        directory = default_cache_dir()
    else:
        text = os.fspath(path)
        if not text:
            raise ValueError("path must name a directory, got ''")
        if "://" in text:
            raise ValueError(
                f"path must be a local directory, got the URL {text!r}; set JAX's "
                "jax_compilation_cache_dir directly for a remote cache"
            )
        directory = Path(text).expanduser()
    # JAX's key for an entry includes the cache's path (it passes a directory inside
    # it to XLA, for GPU autotuning results, in the compile options it hashes), so
    # the path is made canonical: the same directory, reached from another working
    # directory or through a symbolic link, finds the same entries.
    directory = directory.resolve()
    if not jax.config.values["jax_enable_compilation_cache"]:
        return None
    reason = _unusable(directory)
    if reason is not None:
        warnings.warn(
            f"cannot use {directory} as the compilation cache ({reason}); running "
            "without a persistent compilation cache",
            UserWarning,
            stacklevel=2,
        )
        return None
    jax.config.update(
        "jax_persistent_cache_min_compile_time_secs", min_compile_time_secs
    )
    jax.config.update(
        "jax_persistent_cache_min_entry_size_bytes", _NO_MINIMUM_ENTRY_SIZE
    )
    compilation_cache.set_cache_dir(str(directory))
    # JAX opens its cache once, at the first compilation that finds a directory set;
    # forgetting it makes the next compilation open the directory just set.
    compilation_cache.reset_cache()
    return directory
