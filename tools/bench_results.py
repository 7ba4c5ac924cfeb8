"""Regenerate the results table of docs/bench.md from runs, so its numbers are measured, not typed.

    python tools/bench_results.py            print the table
    python tools/bench_results.py --write    and replace the table in docs/bench.md

The runs are exactly those ``tests/bench/test_bench_paper.py`` checks (its ``BASE`` and ``CASES``:
offline, 25 s of the ROC task, pilot model at 2 rad/s), so the published numbers are the ones the
qualitative checks hold for. The runs are deterministic; the table does not depend on the machine's
speed.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "bench"))

from test_bench_paper import BASE, CASES  # noqa: E402

from vsis_hil.bench.run import run_bench  # noqa: E402
from vsis_hil.config import load_config  # noqa: E402
from vsis_hil.schema import merge  # noqa: E402

LABELS = {
    "full": "FULL, CAP 0.9, zeta 0.5 (default)",
    "capr": "CAPR, same settings",
    "cap090": "FULL, CAP 0.9, zeta 0.15",
    "cap025": "FULL, CAP 0.25, zeta 0.15",
    "fl130": "FULL, CAP 0.9, zeta 0.5, FL130, 175 kt (90.0 m/s) IAS",
}
HEADER = ("| run | performance ratio | elevator saturation, longest | elevator increment achieved / requested |\n"
          "|---|---|---|---|\n")


def table() -> str:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in CASES.items():
            cfg = load_config(overrides=merge(BASE, extra))
            m = run_bench(cfg, Path(tmp) / name, figures=False).summary["metrics"]
            if cfg.scenario.model == "CAPR":  # no actuators: nothing saturates, no increment
                sat = inc = "-"
            else:
                sat = f"{m['saturation']['elevator']['max_continuous_s']:.2f} s"
                e = m["increment"]["elevator"]
                inc = f"{e['max_achieved_deg']:.2f} / {e['max_requested_deg']:.2f} deg"
            rows.append(f"| {LABELS[name]} | {m['performance_ratio']:.3f} | {sat} | {inc} |\n")
    return HEADER + "".join(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="replace the table in docs/bench.md")
    args = ap.parse_args()
    text = table()
    print(text, end="")
    if args.write:
        doc = ROOT / "docs" / "bench.md"
        old = doc.read_text()
        pattern = re.escape(HEADER) + r"(\|.*\|\n)+"
        new, n = re.subn(pattern, lambda _: text, old, count=1)
        if n != 1:
            print("docs/bench.md: results table not found", file=sys.stderr)
            return 1
        doc.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
