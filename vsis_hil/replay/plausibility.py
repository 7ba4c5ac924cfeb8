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
* the indicated airspeed against the speeds a Citation-class aircraft flies (``IAS_MAX_M_S``);
* the normal load factor's median against 1 g (a flight's load factor averages about 1 g);
* the pitch and roll rates against the recorded attitude's derivative (the Euler kinematics:
  ``theta_dot = q cos(phi) - r sin(phi)``, ``phi_dot = p + tan(theta) (q sin(phi) + r cos(phi))``),
  when the attitude moves.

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
#: the normal load factor's median must lie in this band, g
NZ_BAND_G = (0.6, 1.6)
#: tolerance of the rates' gain against the attitude's derivative; the aircraft must turn at least
#: this fast (rms of the kinematic rate, rad/s) for the check to be made
RATE_TOL = 0.25
RATE_MIN_RMS_RAD_S = 0.01
RATE_WINDOW_S = 0.2
DEG = np.pi / 180.0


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
    _check_load_factor(frames, protocol, res)
    _check_rates(frames, protocol, res)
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
                # the altitude's differences are the noisier side (0.5 m of noise is 0.7 m/s over
                # 1 s): regressed on the rate of climb, their noise does not bias the gain
                rd = float(np.dot(rr, dh))
                gain = float(np.dot(rr, rr)) / rd if rd != 0.0 else float("inf")  # roc = gain * dh/dt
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


def _check_load_factor(frames, protocol, res: Plausibility) -> None:
    """The normal load factor averages about 1 g in flight (``nz = -f_z/g``, 1 when level)."""
    _t, nz = _series(frames, protocol, "SensorLoadFactor", "Nz")
    if nz.size < 10:
        return
    med = float(np.median(nz))
    lo, hi = NZ_BAND_G
    res.checks["nz"] = f"Nz median {med:.3f} g, expected {lo:g}..{hi:g} g"
    if lo <= med <= hi:
        return
    hint = ""
    if lo <= med / 9.80665 <= hi:
        hint = "; it fits with Nz in m/s^2 (x 0.10197)"
    elif lo <= -med <= hi:
        hint = ("; it fits with the opposite sign (a z-down accelerometer reads -1 g level: scale -1; "
                "the DBC's Nz is -f_z/g)")
    res.problems.append(f"SensorLoadFactor.Nz has a median of {med:.3f} g, a flight's is about 1 g{hint}")


def _check_rates(frames, protocol, res: Plausibility) -> None:
    """Pitch and roll rates against the recorded attitude's derivative (Euler kinematics), as a
    least-squares gain over windows of ``RATE_WINDOW_S``: the attitude's change over each window
    against the kinematic rate integrated over it, so sensor noise averages out of both."""
    t_a, phi = _series(frames, protocol, "SensorAttitude", "Phi")
    _t, theta = _series(frames, protocol, "SensorAttitude", "Theta")
    t_w, p = _series(frames, protocol, "SensorRates", "P")
    _t, q = _series(frames, protocol, "SensorRates", "Q")
    _t, r = _series(frames, protocol, "SensorRates", "R")
    if t_a.size < 20 or t_w.size < 20:
        return
    lo, hi = max(t_a[0], t_w[0]), min(t_a[-1], t_w[-1])
    edges = np.arange(lo, hi, RATE_WINDOW_S)
    inside = (t_w >= lo) & (t_w <= hi)
    if edges.size < 10 or inside.sum() < 20:
        return
    tw = t_w[inside]
    ph, th = _at(t_a, phi, tw), _at(t_a, theta, tw)
    pp, qq, rr = p[inside], q[inside], r[inside]
    for axis, att, kin, rate, angle in (
            ("pitch", theta, qq * np.cos(ph) - rr * np.sin(ph), "SensorRates.Q", "SensorAttitude.Theta"),
            ("roll", phi, pp + np.tan(th) * (qq * np.sin(ph) + rr * np.cos(ph)), "SensorRates.P",
             "SensorAttitude.Phi")):
        d = np.diff(_at(t_a, att, edges)) / RATE_WINDOW_S
        integral = np.concatenate(([0.0], np.cumsum(0.5 * (kin[1:] + kin[:-1]) * np.diff(tw))))
        k = np.diff(_at(tw, integral, edges)) / RATE_WINDOW_S
        # the window means of the rates carry far less noise than the attitude's differences: the
        # gain is the attitude's derivative regressed on them (noise there does not bias it), and
        # whether the aircraft turns is the rates' word
        if float(np.sqrt(np.mean(k ** 2))) < RATE_MIN_RMS_RAD_S:
            res.checks[f"{axis}_rate"] = f"{rate} against d({angle})/dt: the aircraft does not turn enough"
            continue
        kd = float(np.dot(k, d))
        gain = float(np.dot(k, k)) / kd if kd != 0.0 else float("inf")  # kinematic rate = gain * d/dt
        res.checks[f"{axis}_rate"] = f"{rate} against d({angle})/dt over {d.size} windows: gain {gain:.3f}"
        if abs(gain - 1.0) <= RATE_TOL:
            continue
        hint = ""
        for label, g in ((f"{rate} in deg/s (x 0.01745)", 1.0 / DEG), (f"{angle} in degrees (x 0.01745)", DEG),
                         (f"{rate} of the opposite sign (scale -1)", -1.0)):
            if abs(gain / g - 1.0) <= RATE_TOL:
                hint = f"; it fits with {label}"
                break
        res.problems.append(f"{rate} is {gain:.3f} times the recorded {axis} attitude's rate of change{hint}")
