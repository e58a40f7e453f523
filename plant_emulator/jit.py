"""Optional compilation of the SIH twin's tick with numba: one source, run as Python or compiled.

The twin's hot loop (:func:`plant_emulator.simulator_sih.sih_ticks` and the module kernels it calls:
``sensors``, ``mc_rate_control``, ``control_allocator``, ``dynamics``) is written as plain functions on
indexable vectors (offsets, not slices; tuples returned, not out-arrays) and scalars, each marked with
:func:`kernel`. By default they run as Python on lists of Python floats (as fast as hand-written float
code), so the emulator needs no compiler and starts at once. :func:`enable` compiles them with numba for
float64 arrays and rebinds every module-level name of this package that refers to one, so a kernel
calling a kernel calls the compiled one. The machine code is cached (``cache=True``) under ``__pycache__``
for later processes, in a directory named after the kernels' sources, so a change to any of them
recompiles them all. The arithmetic is the same IEEE double arithmetic in the same order either way
(numba's ``fastmath`` is off), so a run gives the same numbers compiled or not
(``tests/plant_emulator/test_jit.py``).

``offboard simulate`` and the campaign runner call :func:`enable` (the fast path); without numba installed
it returns False and everything runs as Python.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

__all__ = ["available", "disable", "enable", "enabled", "kernel", "python"]

F = TypeVar("F", bound=Callable)

_KERNELS: list[Callable] = []
_COMPILED: dict[Callable, Callable] = {}
_enabled = False


def kernel(fn: F) -> F:
    """Mark a module-level function as compilable (it must use only what numba's nopython mode supports)."""
    _KERNELS.append(fn)
    return fn


def available() -> bool:
    """Whether numba can be imported."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def enabled() -> bool:
    return _enabled


def python(fn: F) -> F:
    """The Python function of a kernel, compiled or not (for callers that pass Python lists)."""
    return getattr(fn, "py_func", fn)


def _cache_dir(numba_version: str) -> Path:
    """Where the compiled kernels are kept: ``__pycache__/numba-<hash of the kernels' sources and numba's
    version>`` beside this package (or under the user's cache, or the temporary directory, if that cannot be
    written)."""
    h = hashlib.sha256(numba_version.encode())
    for path in sorted({inspect.getsourcefile(fn) or "" for fn in _KERNELS} | {__file__}):
        h.update(Path(path).read_bytes())
    name = f"numba-{h.hexdigest()[:16]}"
    for base in (Path(__file__).parent / "__pycache__", Path.home() / ".cache" / "l1-offboard",
                 Path(tempfile.gettempdir()) / "l1-offboard"):
        d = base / name
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(d, os.W_OK):
            return d
    return Path(tempfile.mkdtemp(prefix="l1-offboard-numba-"))


def _rebind(mapping: dict[Callable, Callable]) -> None:
    for name, mod in list(sys.modules.items()):
        if mod is None or not (name == __package__ or name.startswith(__package__ + ".")):
            continue
        for attr, val in list(vars(mod).items()):
            try:
                new = mapping.get(val)
            except TypeError:  # an unhashable module attribute
                continue
            if new is not None:
                setattr(mod, attr, new)


def enable() -> bool:
    """Compile the kernels (lazily, at their first call) and use them from now on in this process.
    Returns False (and changes nothing) when numba is not installed."""
    global _enabled
    if _enabled:
        return True
    try:
        import numba
    except ImportError:
        return False
    from . import simulator_sih, vehicle  # noqa: F401  (import every module that defines a kernel)

    # numba keys a cached function by its own file only, so a change in a kernel it calls from another module
    # would not recompile it: the cache lives in a directory named after all the kernels' sources instead
    numba.config.CACHE_DIR = str(_cache_dir(numba.__version__))
    for fn in _KERNELS:
        if fn not in _COMPILED:
            _COMPILED[fn] = numba.njit(cache=True, nogil=True)(fn)
    _rebind(_COMPILED)
    _enabled = True
    return True


def disable() -> None:
    """Back to the Python kernels (for tests that compare the two)."""
    global _enabled
    if not _enabled:
        return
    _rebind({c: fn for fn, c in _COMPILED.items()})
    _enabled = False
