"""Compiled solve loops: in memory, and on disk as ``jax.export`` artefacts where JAX's
persistent compilation cache is on (the command line's ``~/.cache/meshopt_jax``).

JAX's persistent cache keeps XLA executables, but a fresh process still traces and lowers
the optimistix loop before it can look one up. Measured on the main job (built-in model2,
stage 1, warm cache): 1.5 s tracing, 0.6 s lowering and 0.8 s cache loads against 0.1 s of
solving. An exported loop is already lowered: a second process deserialises it (0.06 s)
and only the small jit around ``Exported.call`` is looked up in JAX's cache.

Host code. A loop is found on disk again only when everything that shapes it is the same:
the energy's ``solve_key`` (it must change whenever the energy's code does: `_energy`'s
names its modes, and this package's source hash below covers its code), the solver
options but ``ftol`` (an argument of the loop), the pytree structure of the inputs (its
text: a static field that prints a memory address would give a new key in every process,
so a new file, never a wrong loop), their shapes and dtypes, the export platform, the
versions of JAX, jaxlib, optimistix and equinox, and a hash of this package's source
files. Where JAX's persistent cache is off, or the energy has no ``solve_key`` or cannot
be exported (a host callback in it), the loop is compiled with plain ``jax.jit`` and kept
in memory only: the export's own lowering made the fast test suite's stage-2 tests about
10 % slower. The folder is never pruned: one file per energy, solver options, mesh shape
and source version (78 kB for the main job's stage 1 and polish, which share one).
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import hashlib
import importlib.metadata
import logging
import os
import tempfile
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Loop", "loop_for", "store_dir", "clear_caches"]

_log = logging.getLogger(__name__)

#: Loops kept in memory (the most recently used).
MEMORY_SLOTS = 64


class Loop:
    """``start(leaves) -> carry`` and ``advance(carry, leaves, until, ftol) -> carry``: a
    solve loop over flat lists of arrays (``leaves``: the flattened ``(y0, args)``), jitted
    (``start``, ``advance``: the traced functions, or exported ones' ``call``)."""

    def __init__(self, start, advance):
        self._start = jax.jit(start)
        # the carry is donated: its buffers hold the next carry, not a copy beside it (the
        # driver keeps only the new one): at 1e5 the loop aliases 30 of its 104 MB, and the
        # 1e6 run peaks at 2,400 MB instead of 2,705 (VmHWM), the same mesh
        self._advance = jax.jit(advance, donate_argnums=0)

    def start(self, leaves: Sequence) -> list:
        return self._start(*_canonical(leaves))

    def advance(self, carry: Sequence, leaves: Sequence, until, ftol) -> list:
        return self._advance(_canonical(carry), _canonical(leaves), *_canonical([until, ftol]))


def _canonical(arrays: Sequence) -> list:
    """Strong dtypes, committed to the default device: jit keys its cache on both, and the
    start's weak-typed scalars, or a restart's committed points against the first run's
    uncommitted ones, compiled the whole loop again (7-10 s each at 1e4 triangles)."""
    device = jax.config.jax_default_device or jax.devices()[0]
    return [jax.device_put(jnp.asarray(x, dtype=x.dtype) if getattr(x, "weak_type", False) else x, device)
            for x in arrays]


_MEMORY: collections.OrderedDict = collections.OrderedDict()
_LOCK = threading.Lock()  # solves may run in threads (each tracing its own loop)


def clear_caches() -> None:
    """Forget the loops held in memory (those on disk stay)."""
    with _LOCK:
        _MEMORY.clear()


def store_dir() -> Path | None:
    """Where exported loops are kept: beside JAX's persistent cache, None where it is off."""
    cache = jax.config.jax_compilation_cache_dir
    return Path(cache) / "meshopt_jax_loops" if cache else None


@functools.lru_cache(maxsize=1)
def _environment() -> str:
    """Versions and this package's source hash: a loop from other code is never reused."""
    versions = []
    for name in ("jax", "jaxlib", "optimistix", "equinox"):
        try:
            versions.append(f"{name}={importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            versions.append(f"{name}=?")
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return ";".join(versions) + ";" + digest.hexdigest()


def _specs(leaves: Sequence) -> list[jax.ShapeDtypeStruct]:
    return [jax.ShapeDtypeStruct(np.shape(x), x.dtype) for x in leaves]


def _disk_key(solve_key: str, options, treedef, specs) -> str:
    text = repr((solve_key, options, str(treedef), [(s.shape, str(s.dtype)) for s in specs],
                 jax.export.default_export_platform(), _environment()))
    return hashlib.sha256(text.encode()).hexdigest()


def _read(path: Path, specs):
    """The two exported functions in ``path``, or None (absent, unreadable, another format,
    another platform or other inputs: then it is exported again and the file replaced)."""
    try:
        blob = path.read_bytes()
        n = int.from_bytes(blob[:8], "little")
        start = jax.export.deserialize(bytearray(blob[8 : 8 + n]))
        advance = jax.export.deserialize(bytearray(blob[8 + n :]))
    except Exception as err:  # noqa: BLE001 - any failure means: export again
        if path.exists():
            _log.debug("exported loop %s not usable (%s); exporting again", path.name, err)
        return None
    platform = jax.export.default_export_platform()
    inputs = [(tuple(a.shape), np.dtype(a.dtype)) for a in start.in_avals]
    if platform not in start.platforms or platform not in advance.platforms or inputs != [
        (tuple(s.shape), np.dtype(s.dtype)) for s in specs
    ]:
        _log.debug("exported loop %s is for %s or other inputs; exporting again", path.name, start.platforms)
        return None
    return start, advance


def _write(path: Path, start, advance) -> None:
    """Atomically, so that a run interrupted here leaves no half-written file."""
    tmp = None
    try:
        a, b = start.serialize(), advance.serialize()
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
        with os.fdopen(fd, "wb") as f:
            f.write(len(a).to_bytes(8, "little") + bytes(a) + bytes(b))
        os.replace(tmp, path)
        tmp = None
    except Exception as err:  # noqa: BLE001 - the store is an optimisation: never fail a solve for it
        _log.debug("could not keep the exported loop in %s: %s", path.parent, err)
    finally:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)


def _exported(start_fn, advance_fn, specs):
    """Both functions exported for these inputs (``ftol`` and ``until`` scalars)."""
    start = jax.export.export(jax.jit(start_fn))(*specs)
    carry = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in start.out_avals]
    scalar = [jax.ShapeDtypeStruct((), np.int32), jax.ShapeDtypeStruct((), np.float64)]
    return start, jax.export.export(jax.jit(advance_fn))(carry, specs, *scalar)


def loop_for(
    parts: Callable, options, leaves: Sequence, treedef, build: Callable[[], tuple[Callable, Callable]]
) -> tuple[Loop, int]:
    """The loop for these inputs and how many traces it took (1 where it was traced here,
    0 where memory or disk had it).

    ``build()`` gives the traced ``(start, advance)`` over flat lists (`_solvers`); it is
    called only where neither memory nor disk holds the loop.
    """
    specs = _specs(leaves)
    options = dataclasses.replace(options, ftol=0.0)  # an argument of the loop, not part of it
    memory_key = (parts, options, treedef, tuple((s.shape, s.dtype) for s in specs))
    with _LOCK:
        if memory_key in _MEMORY:
            _MEMORY.move_to_end(memory_key)
            return _MEMORY[memory_key], 0
    solve_key = getattr(parts, "solve_key", None)
    folder = store_dir()
    path = folder / _disk_key(solve_key, options, treedef, specs) if folder is not None and solve_key else None
    found = _read(path, specs) if path is not None else None
    if found is not None:
        loop, traces = Loop(found[0].call, found[1].call), 0
    else:
        start_fn, advance_fn = build()
        loop, traces = Loop(start_fn, advance_fn), 1
        if path is not None:
            try:
                exported = _exported(start_fn, advance_fn, specs)
            except Exception as err:  # noqa: BLE001 - e.g. a host callback in the energy: plain jit then
                _log.debug("solve loop not exported (%s); compiled in memory only", err)
            else:
                loop = Loop(exported[0].call, exported[1].call)
                _write(path, *exported)
    with _LOCK:
        _MEMORY[memory_key] = loop
        if len(_MEMORY) > MEMORY_SLOTS:
            _MEMORY.popitem(last=False)
    return loop, traces
