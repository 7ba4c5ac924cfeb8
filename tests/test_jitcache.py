"""A cached kernel whose callee in another file changed: numba keeps the old machine code, the
bench's cache refresh drops it."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from vsis_hil.jitcache import refresh_stale

ROOT = Path(__file__).resolve().parents[1]

CALL = textwrap.dedent("""
    import sys
    from vsis_hil.jitcache import refresh_stale
    import outer
    if sys.argv[1] == "refresh":
        print("dropped", sorted(refresh_stale([outer.twice])))
    print("result", outer.twice(1.0))
""")


def _write_callee(pkg: Path, add: float, mtime_s: float) -> None:
    path = pkg / "inner.py"
    path.write_text(f"from numba import njit\n\n\n@njit(cache=True)\ndef plus(x):\n    return x + {add}\n")
    os.utime(path, (mtime_s, mtime_s))


def _run(pkg: Path, mode: str) -> list[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(pkg), str(ROOT))), "NUMBA_CACHE_DIR": str(pkg / "cache")}
    env.pop("NUMBA_DISABLE_JIT", None)
    out = subprocess.run([sys.executable, "-c", CALL, mode], env=env, cwd=pkg, capture_output=True, text=True,
                         timeout=120, check=True)
    return out.stdout.split("\n")


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="nothing is compiled or cached")
def test_a_callees_change_in_another_file_recompiles_the_caller(tmp_path):
    (tmp_path / "outer.py").write_text("from numba import njit\nfrom inner import plus\n\n\n"
                                       "@njit(cache=True)\ndef twice(x):\n    return 2.0 * plus(x)\n")
    _write_callee(tmp_path, 1.0, 1_000_000_000)
    assert "result 4.0" in _run(tmp_path, "refresh")          # compiled and cached: 2 (1 + 1)
    _write_callee(tmp_path, 2.0, 1_000_000_100)               # the callee changes, the caller's file does not
    assert "result 4.0" in _run(tmp_path, "plain")            # numba alone: the old machine code
    lines = _run(tmp_path, "refresh")
    assert "result 6.0" in lines                              # 2 (1 + 2)
    assert any(line.startswith("dropped") and "'twice'" in line for line in lines)
    assert "dropped []" in _run(tmp_path, "refresh")          # recorded: nothing stale any more


def test_refresh_is_a_no_op_for_plain_functions():
    assert refresh_stale([len, lambda x: x]) == []
