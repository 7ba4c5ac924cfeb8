"""Is a recording's air data physically consistent? Catch unit mistakes before a replay.

A recording mapped to the DBC's signals carries SI units by the mapping's word: ``Altitude`` in
metres, ``Ias`` and ``Tas`` in m/s, ``Roc`` in m/s. A column in feet or knots under such a label
passes every range check (13,117 "m", 214 "m/s" are in range) and makes the controller fly a
different aircraft. :func:`check_air_data` compares the recording with the standard atmosphere
and with itself:

* true and indicated airspeed: ``Tas / Ias`` against ``sqrt(rho0 / rho(h))`` of the ISA at the
  recorded altitude (equivalent airspeed for indicated; at the Mach numbers this aircraft flies the
  compressibility difference is under 2 %);
* the rate of climb against the recorded altitude's own derivative (over windows of 1 s);
* the indicated airspeed against the speeds a Citation-class aircraft flies (``IAS_MAX_M_S``).

When a check fails it tries the usual unit mistakes (feet for metres, knots for m/s, feet per
minute for m/s) and names the one that makes the recording consistent. The replay refuses a
recording that fails (``--no-plausibility`` replays it anyway).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_plant.atmosphere import isa_array

FT = 0.3048
KT = 1852.0 / 3600.0
FPM = FT / 60.0
#: highest indicated airspeed of the bench's aircraft class (Citation II V_MO 262 KIAS), with margin
IAS_MAX_M_S = 150.0
#: tolerances: the speed ratio to the ISA's, the climb rate's gain against the altitude's derivative
RATIO_TOL = 0.10
ROC_TOL = 0.25


@dataclass
class Plausibility:
    """What :func:`check_air_data` found: the checks made (name -> text), the problems found (each
    naming the likely unit mistake when one fits)."""

    checks: dict[str, str] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def _series(frames, protocol, message: str, signal: str) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of one signal in ``frames`` (python-can messages with ``channel`` = bus)."""
    codec = protocol.message(message)
    py = next(s.py_name for s in codec.signals if s.dbc_name == signal)
    ts, vs = [], []
    for m in frames:
        if m.arbitration_id == codec.frame_id and m.channel == codec.bus and len(m.data) == codec.dlc:
            ts.append(float(m.timestamp))
            vs.append(float(codec.decode(bytes(m.data))[py]))
    return np.asarray(ts), np.asarray(vs)


def _isa_ratio(h_m: np.ndarray) -> np.ndarray:
    """sqrt(rho0 / rho(h)): true over equivalent airspeed in the standard atmosphere."""
    rho0 = float(isa_array(np.zeros(1))[2][0])
    return np.sqrt(rho0 / isa_array(np.asarray(h_m, dtype=float))[2])


def _at(t_src, v_src, t):
    return np.interp(t, t_src, v_src)


def check_air_data(frames, protocol) -> Plausibility:
    """Check the air data of a recording (see the module docstring); frames without air data give
    an empty result."""
    res = Plausibility()
    t_h, h = _series(frames, protocol, "SensorAirData2", "Altitude")
    t_i, ias = _series(frames, protocol, "SensorAirData2", "Ias")
    t_t, tas = _series(frames, protocol, "SensorAirData", "Tas")
    t_r, roc = _series(frames, protocol, "SensorAirData2", "Roc")
    if h.size < 2:
        return res
    # 1. TAS / IAS against the ISA at the altitude
    if ias.size and tas.size:
        t = t_t
        ias_t = _at(t_i, ias, t)
        h_t = _at(t_h, h, t)
        flying = ias_t > 20.0
        if flying.sum() >= 10:
            ratio = float(np.median(tas[flying] / ias_t[flying]))
            want = float(np.median(_isa_ratio(h_t[flying])))
            res.checks["tas_ias"] = f"Tas/Ias {ratio:.3f}, ISA at the altitude {want:.3f}"
            if abs(ratio / want - 1.0) > RATIO_TOL:
                hint = ""
                if abs(ratio / float(np.median(_isa_ratio(h_t[flying] * FT))) - 1.0) <= RATIO_TOL:
                    hint = "; it fits with Altitude in feet (x 0.3048)"
                elif abs(ratio * KT / want - 1.0) <= RATIO_TOL:
                    hint = "; it fits with Tas in knots (x 0.5144)"
                elif abs(ratio / KT / want - 1.0) <= RATIO_TOL:
                    hint = "; it fits with Ias in knots (x 0.5144)"
                res.problems.append(f"SensorAirData.Tas / SensorAirData2.Ias is {ratio:.3f}, the standard "
                                    f"atmosphere at the recorded altitude (median {float(np.median(h_t)):.0f} m) "
                                    f"gives {want:.3f}{hint}")
    # 2. the indicated airspeed against the aircraft's speeds
    if ias.size:
        top = float(np.percentile(ias, 95))
        res.checks["ias"] = f"Ias p95 {top:.1f} m/s, aircraft up to {IAS_MAX_M_S:.0f} m/s"
        if top > IAS_MAX_M_S:
            hint = "; in knots it would be {:.1f} m/s".format(top * KT) if top * KT <= IAS_MAX_M_S else ""
            res.problems.append(f"SensorAirData2.Ias reaches {top:.1f} m/s (95th percentile), above any speed "
                                f"this aircraft flies ({IAS_MAX_M_S:.0f} m/s){hint}")
    # 3. the rate of climb against the altitude's derivative, over 1 s windows
    if roc.size and t_h[-1] - t_h[0] >= 5.0:
        edges = np.arange(t_h[0], t_h[-1], 1.0)
        if edges.size >= 5:
            hh = _at(t_h, h, edges)
            dh = np.diff(hh) / np.diff(edges)
            rr = _at(t_r, roc, 0.5 * (edges[1:] + edges[:-1]))
            spread = float(np.std(dh))
            res.checks["roc"] = f"Roc against d(Altitude)/dt over {dh.size} windows of 1 s"
            if spread > 0.5 and float(np.std(rr)) > 0.1:
                gain = float(np.dot(rr, dh) / np.dot(dh, dh))  # roc = gain * dh/dt
                res.checks["roc"] += f": gain {gain:.3f}"
                if abs(gain - 1.0) > ROC_TOL:
                    hint = ""
                    for label, g in (("Altitude in feet (x 0.3048)", FT), ("Roc in ft/min (x 0.00508)", 1.0 / FPM),
                                     ("Roc in feet per second (x 0.3048)", 1.0 / FT)):
                        if abs(gain / g - 1.0) <= ROC_TOL:
                            hint = f"; it fits with {label}"
                            break
                    res.problems.append(f"SensorAirData2.Roc is {gain:.3f} times the recorded altitude's rate of "
                                        f"change{hint}")
    return res
