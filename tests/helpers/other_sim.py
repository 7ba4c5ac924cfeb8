"""A flight recording made by another simulator: JSBSim's business jet (``global5000``).

Flown as the flight-test engineer of the sensors-replay workflow flew it: trimmed at 4000 m and
110 m/s TAS, a pitch doublet, then a roll doublet, sampled at 1 kHz (or less) and written in SI
units as a CSV with the column names a data system would use, with a mapping of its sensor
columns to the DBC signals written the way docs/replay.md describes. JSBSim is the ``jsbsim``
extra (``pip install -e '.[jsbsim]'``); tests that use this module skip without it.

JSBSim's outputs and ours share the body axes (x forward, y right, z down), the Euler angles and
the load factors ``nx = f_x/g``, ``ny = f_y/g``, ``nz = -f_z/g`` (1 in level flight), so the
mapping needs units only, no sign changes (docs/replay.md, "Sign conventions").
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import yaml

FT = 0.3048
KT = 1852.0 / 3600.0

#: CSV column -> (JSBSim property, factor to SI, DBC signal, unit the column is in)
COLUMNS = {
    "p": ("velocities/p-rad_sec", 1.0, "SensorRates.P", "rad/s"),
    "q": ("velocities/q-rad_sec", 1.0, "SensorRates.Q", "rad/s"),
    "r": ("velocities/r-rad_sec", 1.0, "SensorRates.R", "rad/s"),
    "pdot": ("accelerations/pdot-rad_sec2", 1.0, "SensorAngAccel.PDot", "rad/s^2"),
    "qdot": ("accelerations/qdot-rad_sec2", 1.0, "SensorAngAccel.QDot", "rad/s^2"),
    "rdot": ("accelerations/rdot-rad_sec2", 1.0, "SensorAngAccel.RDot", "rad/s^2"),
    "phi": ("attitude/phi-rad", 1.0, "SensorAttitude.Phi", "rad"),
    "theta": ("attitude/theta-rad", 1.0, "SensorAttitude.Theta", "rad"),
    "psi": ("attitude/psi-rad", 1.0, "SensorAttitude.Psi", "rad"),
    "tas": ("velocities/vtrue-fps", FT, "SensorAirData.Tas", "m/s"),
    "alpha": ("aero/alpha-rad", 1.0, "SensorAirData.Alpha", "rad"),
    "beta": ("aero/beta-rad", 1.0, "SensorAirData.Beta", "rad"),
    "ias": ("velocities/vc-kts", KT, "SensorAirData2.Ias", "m/s"),
    "alt": ("position/h-sl-meters", 1.0, "SensorAirData2.Altitude", "m"),
    "roc": ("velocities/h-dot-fps", FT, "SensorAirData2.Roc", "m/s"),
    "nx": ("accelerations/Nx", 1.0, "SensorLoadFactor.Nx", "g"),
    "ny": ("accelerations/Ny", 1.0, "SensorLoadFactor.Ny", "g"),
    "nz": ("accelerations/Nz", 1.0, "SensorLoadFactor.Nz", "g"),
}

#: the manoeuvres, s: elevator doublet (nose down first: a positive elevator command), then aileron
PITCH_DOUBLET_S = (3.0, 4.0, 5.0)
ROLL_DOUBLET_S = (6.0, 7.0, 8.0)


def _doublet(t: float, times, amplitude: float) -> float:
    a, b, c = times
    return amplitude if a <= t < b else (-amplitude if b <= t < c else 0.0)


def fly(duration_s: float = 11.0, *, alt_m: float = 4000.0, tas_m_s: float = 110.0,
        dt_s: float = 0.001) -> dict[str, np.ndarray]:
    """JSBSim's global5000 trimmed at ``alt_m``/``tas_m_s``, doublets in pitch and roll; returns
    ``time_s`` and every column of :data:`COLUMNS` in SI units, one sample per ``dt_s``."""
    import jsbsim

    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    # the model's own output directive opens global5000.csv where it is told (the working
    # directory by default): a folder that goes away, and no output written to it
    scratch = tempfile.TemporaryDirectory()
    fdm.set_output_path(scratch.name)
    fdm.load_model("global5000")
    fdm.disable_output()
    fdm.set_dt(dt_s)
    fdm["ic/h-sl-ft"] = alt_m / FT
    fdm["ic/vt-fps"] = tas_m_s / FT
    fdm["ic/gamma-deg"] = 0.0
    fdm["ic/psi-true-deg"] = 0.0
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    fdm["gear/gear-cmd-norm"] = 0.0
    fdm.run()
    fdm["simulation/do_simple_trim"] = 1
    n = int(round(duration_s / dt_s))
    out = {"time_s": np.arange(n) * dt_s}
    cols = {c: np.empty(n) for c in COLUMNS}
    for i in range(n):
        t = i * dt_s
        fdm["fcs/elevator-cmd-norm"] = _doublet(t, PITCH_DOUBLET_S, 0.1)
        fdm["fcs/aileron-cmd-norm"] = _doublet(t, ROLL_DOUBLET_S, 0.2)
        for c, (prop, factor, _sig, _unit) in COLUMNS.items():
            cols[c][i] = fdm[prop] * factor
        fdm.run()
    out.update(cols)
    del fdm
    scratch.cleanup()
    return out


def write_recording(data: dict[str, np.ndarray], directory: Path, *, every: int = 1,
                    altitude_in_feet: bool = False, stem: str = "flight") -> tuple[Path, Path]:
    """The CSV (every ``every``-th sample) and its mapping YAML. ``altitude_in_feet``: the
    altitude column written in feet but mapped as metres (the unit mistake the plausibility check
    must catch)."""
    directory.mkdir(parents=True, exist_ok=True)
    names = ["time_s", *COLUMNS]
    table = np.column_stack([data[c][::every] for c in names])
    if altitude_in_feet:
        table[:, names.index("alt")] /= FT
    csv = directory / f"{stem}.csv"
    np.savetxt(csv, table, delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    mapping = {"time": {"column": "time_s", "unit": "s"},
               "signals": {c: {"signal": sig, "unit": unit} for c, (_p, _f, sig, unit) in COLUMNS.items()}}
    yml = directory / f"{stem}.yaml"
    yml.write_text(yaml.safe_dump(mapping, sort_keys=False))
    return csv, yml
