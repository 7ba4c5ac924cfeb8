"""Whether the bench's compiled tick kernels are already in numba's on-disk cache, and a cache that
is stale because a kernel they call changed.

The plant, servo, interlock, law and pilot kernels and the frame plane's are compiled by numba on their first call and cached next to
their modules (``cache=True``); the first run on a machine pays the compilation (tens of seconds on
the 2-core reference machine), every later run loads the cache. The bench says so in one line
rather than seeming to hang.

Numba keys a cached kernel on its own source file only: a kernel that calls kernels of other files
(the batch's closed loop calls the law, the servo, the plant and the pilot; the law calls its
filters and reference models) keeps its old machine code when only those files change, and runs
the old arithmetic without a word. :func:`refresh_stale` records, beside each cached kernel's
index, the source files of every kernel it reaches, and drops the index (numba then recompiles)
when one of them has changed since. :func:`kernels_cached` calls it first.
"""

from __future__ import annotations

import json
import os
import types

__all__ = ["bench_kernels", "kernels_cached", "refresh_stale"]


def bench_kernels() -> list:
    """The kernels a bench run calls from Python (each compiles its callees in)."""
    from servo_emulator.first_order import servo_step
    from servo_emulator.interlock import interlock_tick
    from sim_plant.kernels import plant_sim_tick
    from vsis_hil.control.law import law_tick
    from vsis_hil.protocol.plane import deliver_tick, encode_tick
    from vsis_hil.stick import pilot_tick

    return [plant_sim_tick, servo_step, law_tick, interlock_tick, deliver_tick, encode_tick, pilot_tick]


def _is_kernel(obj) -> bool:
    return hasattr(obj, "py_func") and hasattr(obj, "_cache")


def _callees(kernel) -> list:
    """The compiled kernels ``kernel``'s source names: globals, and attributes of the modules it
    names (``L.law_tick``)."""
    f = kernel.py_func
    g = f.__globals__
    names: set[str] = set()
    codes = [f.__code__]
    while codes:
        code = codes.pop()
        names.update(code.co_names)
        codes.extend(c for c in code.co_consts if isinstance(c, types.CodeType))
    out = []
    for n in names:
        obj = g.get(n)
        if _is_kernel(obj):
            out.append(obj)
        elif isinstance(obj, types.ModuleType):
            out.extend(a for a in (getattr(obj, m, None) for m in names) if _is_kernel(a))
    return out


def _closure(kernel) -> list:
    seen: dict[int, object] = {}
    todo = [kernel]
    while todo:
        k = todo.pop()
        if id(k) in seen:
            continue
        seen[id(k)] = k
        todo.extend(_callees(k))
    return list(seen.values())


def _stamp(kernels) -> dict[str, list]:
    files = sorted({os.path.abspath(k.py_func.__code__.co_filename) for k in kernels})
    out = {}
    for path in files:
        st = os.stat(path)
        out[path] = [st.st_mtime_ns, st.st_size]
    return out


def refresh_stale(kernels: list) -> list[str]:
    """Drop the on-disk cache of every kernel in ``kernels`` or reached from them whose callees'
    source files changed since it was cached (or that has no record of them yet), so numba
    recompiles it at its first call. Returns the names of the kernels dropped. Call it before the
    kernels' first call in the process; a no-op under ``NUMBA_DISABLE_JIT=1`` or a numba whose
    cache layout differs."""
    dropped = []
    try:
        every: dict[int, object] = {}
        for k in kernels:
            if _is_kernel(k):
                every.update((id(c), c) for c in _closure(k))
        for k in every.values():
            index = getattr(getattr(k._cache, "_cache_file", None), "_index_path", None)
            if index is None:
                continue
            stamp = _stamp(_closure(k))
            record = index + ".deps.json"
            try:
                with open(record) as fh:
                    old = json.load(fh)
            except (OSError, ValueError):
                old = None
            if old == stamp:
                continue
            if os.path.exists(index):
                os.remove(index)
                dropped.append(k.py_func.__qualname__)
            os.makedirs(os.path.dirname(index), exist_ok=True)
            with open(record, "w") as fh:
                json.dump(stamp, fh)
    except Exception:  # a private numba layout changed: a stale cache is then numba's own behaviour
        return dropped
    return dropped


def kernels_cached(kernels: list | None = None) -> bool | None:
    """True when every bench kernel (or every one of ``kernels``) has a cache index on disk; None
    when that cannot be told (``NUMBA_DISABLE_JIT=1``, caching off, or a numba that lays its cache
    out differently). A cache made stale by a change in a kernel it calls is dropped first
    (:func:`refresh_stale`), so it counts as not cached."""
    refresh_stale(bench_kernels() if kernels is None else kernels)
    try:
        for f in (bench_kernels() if kernels is None else kernels):
            cache = getattr(f, "_cache", None)
            path = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
            if path is None:
                return None
            if not os.path.exists(path):
                return False
        return True
    except Exception:  # a private numba layout changed: the message is a courtesy, never a failure
        return None
