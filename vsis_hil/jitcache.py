"""Whether the bench's compiled tick kernels are already in numba's on-disk cache.

The plant, servo, interlock, law and pilot kernels and the frame plane's are compiled by numba on their first call and cached next to
their modules (``cache=True``); the first run on a machine pays the compilation (tens of seconds on
the 2-core reference machine), every later run loads the cache. The bench says so in one line
rather than seeming to hang.
"""

from __future__ import annotations

import os

__all__ = ["batch_kernels", "bench_kernels", "kernels_cached"]


def bench_kernels() -> list:
    """The kernels a bench run calls from Python (each compiles its callees in)."""
    from servo_emulator.first_order import servo_step
    from servo_emulator.interlock import interlock_tick
    from sim_plant.kernels import plant_sim_tick
    from vsis_hil.control.law import law_tick
    from vsis_hil.protocol.plane import deliver_tick, encode_tick
    from vsis_hil.stick import pilot_tick

    return [plant_sim_tick, servo_step, law_tick, interlock_tick, deliver_tick, encode_tick, pilot_tick]


def batch_kernels() -> list:
    """The kernels of the batch path (:mod:`vsis_hil.hq.kernel`: the closed loop over runs)."""
    from vsis_hil.hq.kernel import fly_chunk

    return [fly_chunk]


def kernels_cached(kernels: list | None = None) -> bool | None:
    """True when every bench kernel (or every one of ``kernels``) has a cache index on disk; None
    when that cannot be told (``NUMBA_DISABLE_JIT=1``, caching off, or a numba that lays its cache
    out differently)."""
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
