"""Synthetic "flight recordings" in every input format, so tests and users have data.

Two sources:

* :func:`scripted_frames`: frames generated with the DBC codec at every message's DBC cycle time
  (lock-step-only clock frames and event messages left out), for a scripted climb/descent task
  after the paper's experiment (section V: rate of climb +-1000 ft/min, switching every 10 s).
  The signals are smooth, kinematically plausible shapes, not a flight-dynamics simulation: they
  exercise the protocol, the formats and the timing, not the physics.
* :func:`noisy_copy`: the frames of a recorded bench run (an MCAP log) with Gaussian noise added
  to the sensor signals, re-encoded with their recorded alive counters and fresh CRCs.

:func:`write_formats` writes frames as candump ``.log``, ``.asc``, ``.blf``, ``.trc``, MCAP,
MATLAB ``.mat``, the per-message CSV export, and a flight-test style CSV in engineering units
(``deg``, ``ft``, ``ft/min``, ``kt``) with the YAML mapping that converts them.
"""

from __future__ import annotations

import math
import os
from typing import Iterable, Mapping, Sequence

import can
import numpy as np
import yaml

from vsis_hil.errors import ConfigError
from vsis_hil.protocol.busload import classic_frame_bits
from vsis_hil.protocol.codec import MessageCodec
from vsis_hil.protocol.dbc import Protocol, load_protocol
from vsis_hil.protocol.e2e import COUNTER_MODULO, frame_crc
from vsis_hil.protocol.contract import NodeState

__all__ = ["scripted_frames", "noisy_copy", "write_formats", "SYNTH_FORMATS", "SENSOR_NOISE",
           "FLIGHT_COLUMNS"]

#: 1-sigma noise per sensor signal, in the DBC unit, at noise factor 1
SENSOR_NOISE: dict[str, dict[str, float]] = {
    "SensorRates": {"p_rad_s": 1e-3, "q_rad_s": 1e-3, "r_rad_s": 1e-3},
    "SensorAngAccel": {"p_dot_rad_s2": 2e-2, "q_dot_rad_s2": 2e-2, "r_dot_rad_s2": 2e-2},
    "SensorAttitude": {"phi_rad": 5e-4, "theta_rad": 5e-4, "psi_rad": 5e-4},
    "SensorAirData": {"tas_m_s": 0.1, "alpha_rad": 5e-4, "beta_rad": 5e-4},
    "SensorAirData2": {"ias_m_s": 0.1, "alt_m": 0.5, "roc_m_s": 0.05},
    "SensorLoadFactor": {"nx_g": 2e-3, "ny_g": 2e-3, "nz_g": 2e-3},
}

#: flight-test CSV columns: column -> (Message.Signal, unit written)
FLIGHT_COLUMNS: dict[str, tuple[str, str]] = {
    "stick_pitch_deg": ("Stick.PitchStick", "deg"), "stick_roll_deg": ("Stick.RollStick", "deg"),
    "hands_on": ("Stick.HandsOn", ""),
    "p_deg_s": ("SensorRates.P", "deg/s"), "q_deg_s": ("SensorRates.Q", "deg/s"),
    "r_deg_s": ("SensorRates.R", "deg/s"),
    "pdot_deg_s2": ("SensorAngAccel.PDot", "deg/s^2"), "qdot_deg_s2": ("SensorAngAccel.QDot", "deg/s^2"),
    "rdot_deg_s2": ("SensorAngAccel.RDot", "deg/s^2"),
    "phi_deg": ("SensorAttitude.Phi", "deg"), "theta_deg": ("SensorAttitude.Theta", "deg"),
    "psi_deg": ("SensorAttitude.Psi", "deg"),
    "tas_kt": ("SensorAirData.Tas", "kt"), "alpha_deg": ("SensorAirData.Alpha", "deg"),
    "beta_deg": ("SensorAirData.Beta", "deg"),
    "ias_kt": ("SensorAirData2.Ias", "kt"), "alt_ft": ("SensorAirData2.Altitude", "ft"),
    "roc_ft_min": ("SensorAirData2.Roc", "ft/min"),
    "nx_g": ("SensorLoadFactor.Nx", "g"), "ny_g": ("SensorLoadFactor.Ny", "g"),
    "nz_g": ("SensorLoadFactor.Nz", "g"),
}

#: ``write_formats`` format -> file name pattern
SYNTH_FORMATS: dict[str, str] = {
    "candump": "{stem}.log", "asc": "{stem}.asc", "blf": "{stem}.blf", "trc": "{stem}.trc",
    "mcap": "{stem}.mcap", "mat": "{stem}.mat", "csv": "{stem}_csv/index.yaml",
    "flight_csv": "{stem}.flight.csv",
}

G = 9.80665
_ROC_CMD_M_S = 1000 * 0.3048 / 60  # the task's +-1000 ft/min


def _smooth_square(t: float, half_period_s: float, tau_s: float) -> float:
    """+-1 square wave switching every ``half_period_s``, through a first-order lag ``tau_s``
    (closed form, so any sample time gives the same value)."""
    k = math.floor(t / half_period_s)
    s = 1.0 if k % 2 == 0 else -1.0
    since = t - k * half_period_s
    prev = -s if k > 0 else 0.0
    return s + (prev - s) * math.exp(-since / tau_s)


def _state(t: float, tas: float, alt0: float) -> dict[str, float]:
    """The scripted task: physical quantities at time ``t`` (s after the start)."""
    roc_unit = _smooth_square(t, 10.0, 1.2)
    roc = _ROC_CMD_M_S * roc_unit
    gamma = math.asin(max(-1.0, min(1.0, roc / tas)))
    dt = 1e-3
    gamma_dot = (math.asin(_ROC_CMD_M_S * _smooth_square(t + dt, 10.0, 1.2) / tas) - gamma) / dt
    alpha0 = 0.045
    phi = math.radians(8.0) * math.sin(2 * math.pi * t / 14.0)
    p = math.radians(8.0) * (2 * math.pi / 14.0) * math.cos(2 * math.pi * t / 14.0)
    p_dot = -math.radians(8.0) * (2 * math.pi / 14.0) ** 2 * math.sin(2 * math.pi * t / 14.0)
    q = gamma_dot
    theta = gamma + alpha0
    # altitude: integral of the lagged square wave, closed form per half period
    alt = alt0 + _alt_integral(t)
    r = G * math.tan(phi) / tas
    return {
        "phi": phi, "theta": theta, "psi": (1.0 + 0.01 * t) % (2 * math.pi), "p": p, "q": q, "r": r,
        "p_dot": p_dot, "q_dot": 0.0, "r_dot": 0.0, "tas": tas, "alpha": alpha0, "beta": 0.0,
        "alt": alt, "roc": roc, "nz": 1.0 / max(math.cos(phi), 0.5) + tas * q / G,
        "stick_pitch": 6.0 * roc_unit, "stick_roll": 5.0 * math.cos(2 * math.pi * t / 14.0),
        "de": -0.02 - 0.5 * q, "da": -0.3 * p, "dr": 0.1 * r,
    }


def _alt_integral(t: float) -> float:
    h, tau, total, start, k = 10.0, 1.2, 0.0, 0.0, 0
    while start < t:
        end = min(start + h, t)
        s = 1.0 if k % 2 == 0 else -1.0
        prev = -s if k > 0 else 0.0
        span = end - start
        total += s * span + (prev - s) * tau * (1 - math.exp(-span / tau))
        start, k = start + h, k + 1
    return _ROC_CMD_M_S * total


def _clip(codec: MessageCodec, values: dict[str, float]) -> dict[str, float]:
    out = {}
    for s in codec.signals:
        if s.py_name in values:
            out[s.py_name] = min(max(values[s.py_name], s.minimum), s.maximum)
    return out


def _values(codec: MessageCodec, st: Mapping[str, float], tick: int) -> dict[str, float]:
    n = codec.name
    if n == "SensorRates":
        v = {"p_rad_s": st["p"], "q_rad_s": st["q"], "r_rad_s": st["r"]}
    elif n == "SensorAngAccel":
        v = {"p_dot_rad_s2": st["p_dot"], "q_dot_rad_s2": st["q_dot"], "r_dot_rad_s2": st["r_dot"]}
    elif n == "SensorAttitude":
        v = {"phi_rad": st["phi"], "theta_rad": st["theta"], "psi_rad": st["psi"]}
    elif n == "SensorAirData":
        v = {"tas_m_s": st["tas"], "alpha_rad": st["alpha"], "beta_rad": st["beta"]}
    elif n == "SensorAirData2":
        v = {"ias_m_s": st["tas"] * 0.82, "alt_m": st["alt"], "roc_m_s": st["roc"]}
    elif n == "SensorLoadFactor":
        v = {"nx_g": 0.02, "ny_g": 0.0, "nz_g": st["nz"]}
    elif n == "Stick":
        v = {"pitch_deg": st["stick_pitch"], "roll_deg": st["stick_roll"], "hands_on": 1}
    elif n == "SurfaceCmd":
        v = {"de_cmd_rad": st["de"], "da_cmd_rad": st["da"], "dr_cmd_rad": st["dr"]}
    elif n.endswith("ServoStatus"):
        d = {"Elevator": st["de"], "Aileron": st["da"], "Rudder": st["dr"]}[n[:-len("ServoStatus")]]
        v = {"surface_rad": d, "servo_rad": 1.4 * d, "current_a": 12.0 * d, "engaged": 1,
             "active": 1, "saturated": 0, "torque_limited": 0, "fault": 0, "reduction_active": 0}
    elif n.endswith("ServoAux"):
        v = {"headroom_up_a": 3.0, "headroom_down_a": 2.5, "headroom_up_rad": 0.02,
             "headroom_down_rad": 0.015, "i_max_a": 4.0, "actuator_model": 0}
    elif n == "SurfaceLoads":
        v = {"he_nm": -300.0 * st["de"], "ha_nm": -150.0 * st["da"], "hr_nm": -100.0 * st["dr"]}
    elif n == "MechControls":
        v = {"de_mech_rad": st["de"], "da_mech_rad": st["da"], "dr_mech_rad": st["dr"]}
    elif n == "InterlockStatus":
        v = {"state": 3, "reason": 0, "armed_pitch": 1, "armed_roll": 1, "fault_latched": 0,
             "event_count": 2}
    elif n.startswith("Heartbeat_"):
        v = {"node_state": int(NodeState.RUNNING)}
    else:
        v = {}
    for s in codec.signals:  # panel forces, triggers and anything not scripted: 0 in range
        if s.py_name in codec.py_names and s.py_name not in v:
            v[s.py_name] = 0.0
    return _clip(codec, v)


def scripted_frames(duration_s: float = 20.0, *, protocol: Protocol | None = None,
                    start_unix_s: float = 1_767_225_600.0, tas_m_s: float = 110.0,
                    alt_m: float = 4000.0, noise: float = 1.0, seed: int = 0) -> list[can.Message]:
    """Frames of the scripted climb/descent task at every message's DBC cycle time.

    Parameters
    ----------
    duration_s : float
        Length of the recording, s.
    start_unix_s : float
        Log time of the first frame, s since the Unix epoch (default 2026-01-01 00:00 UTC).
    tas_m_s, alt_m : float
        Flight condition (default the paper's best condition, 4000 m and 110 m/s).
    noise : float
        Factor on :data:`SENSOR_NOISE` (0: none).
    seed : int
        Seed of the noise generator.

    Returns
    -------
    list of can.Message
        In time order. Each bus sends its frames of a millisecond in DBC order, one after the
        other at their worst-case transmission time (bit stuffing included), rounded to the
        microsecond the log formats keep. ``channel`` is the bus name.
    """
    if not duration_s > 0:
        raise ConfigError("duration_s", f"expected > 0, got {duration_s!r}")
    if not noise >= 0:
        raise ConfigError("noise", f"expected >= 0, got {noise!r}")
    protocol = protocol or load_protocol()
    rng = np.random.default_rng(seed)
    periodic = [c for c in protocol.all_messages()
                if c.send_type == "Cyclic" and c.cycle_time_ms and not c.lockstep_only]
    counters = {(c.bus, c.name): 0 for c in periodic}
    bit_s = {b: 1.0 / protocol.bus(b).nominal_bitrate for b in protocol.buses}
    frames = []
    n_ticks = int(round(duration_s * 1000))
    for k in range(n_ticks):
        t = k * 1e-3
        st = None
        busy_until = {b: t for b in protocol.buses}  # frames of one bus follow each other
        for c in periodic:
            if k % c.cycle_time_ms != c.start_delay_ms:  # the DBC's schedule: cycle and start delay
                continue
            if st is None:
                st = _state(t, tas_m_s, alt_m)
            values = _values(c, st, k)
            sigma = SENSOR_NOISE.get(c.name)
            if sigma and noise:
                values = _clip(c, {n: v + noise * sigma.get(n, 0.0) * rng.standard_normal()
                                   for n, v in values.items()})
            key = (c.bus, c.name)
            data = c.encode(values, counters[key])
            counters[key] = (counters[key] + 1) % COUNTER_MODULO
            sent = busy_until[c.bus]
            busy_until[c.bus] = sent + classic_frame_bits(c.dlc, c.is_extended) * bit_s[c.bus]
            frames.append(can.Message(timestamp=round(start_unix_s + sent, 6),
                                      arbitration_id=c.frame_id, is_extended_id=c.is_extended,
                                      data=data, channel=c.bus, check=False))
    frames.sort(key=lambda m: m.timestamp)  # stable: DBC order among frames of equal time
    return frames


def noisy_copy(frames: Sequence[can.Message], *, protocol: Protocol | None = None,
               noise: float = 1.0, seed: int = 0) -> list[can.Message]:
    """The frames (``channel`` = bus name) with noise on the sensor signals
    (:data:`SENSOR_NOISE` times ``noise``), clipped to the DBC ranges; counters kept, CRCs
    recomputed. Other frames are copied unchanged."""
    protocol = protocol or load_protocol()
    rng = np.random.default_rng(seed)
    out = []
    for m in frames:
        codec = protocol.bus(m.channel).by_id.get(m.arbitration_id) \
            if m.channel in protocol.buses else None
        sigma = SENSOR_NOISE.get(codec.name) if codec is not None else None
        data = bytes(m.data)
        if sigma and noise and len(data) == codec.dlc:
            values = codec.decode(data)
            values = _clip(codec, {n: v + noise * sigma.get(n, 0.0) * rng.standard_normal()
                                   for n, v in values.items()})
            enc = codec.encode(values, codec.counter_of(data) % COUNTER_MODULO)
            if codec.protected:
                enc[1] = (enc[1] & 0xF0) | codec.counter_of(data)
                enc[0] = frame_crc(codec.data_id, enc)
            data = bytes(enc)
        out.append(can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id,
                               is_extended_id=m.is_extended_id, is_remote_frame=m.is_remote_frame,
                               is_error_frame=m.is_error_frame, channel=m.channel, dlc=m.dlc,
                               data=data, is_fd=m.is_fd, is_rx=m.is_rx, check=False))
    return out


def _flight_csv(frames: Sequence[can.Message], path: str, protocol: Protocol) -> str:
    """The flight-test style CSV (engineering units, one row per frame time, blank cells for
    messages without a frame at that time) and its mapping ``<stem>.yaml``; returns the mapping
    path."""
    from vsis_hil.replay.inputs import unit_factor

    by_msg: dict[str, list[tuple[str, str, float]]] = {}
    for col, (target, unit) in FLIGHT_COLUMNS.items():
        msg, sig = target.split(".")
        codec = protocol.message(msg)
        s = next(s for s in codec.signals if s.dbc_name == sig)
        factor = unit_factor(s.unit, unit) if unit else 1.0
        by_msg.setdefault(msg, []).append((col, s.py_name, factor))
    columns = list(FLIGHT_COLUMNS)
    rows: list[dict] = []
    last_t = None
    for m in frames:
        if m.channel not in protocol.buses:
            continue
        codec = protocol.bus(m.channel).by_id.get(m.arbitration_id)
        if codec is None or codec.name not in by_msg:
            continue
        values = codec.decode(m.data)
        if last_t != m.timestamp or any(c in rows[-1] for c, _, _ in by_msg[codec.name]):
            rows.append({"time_s": m.timestamp})
            last_t = m.timestamp
        for col, py, factor in by_msg[codec.name]:
            rows[-1][col] = values[py] * factor
    t0 = rows[0]["time_s"] if rows else 0.0
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write("# synthetic flight recording (vsis-hil replay synth); engineering units\n")
        f.write(",".join(["time_s"] + columns) + "\n")
        for r in rows:
            cells = [f"{r['time_s'] - t0:.6f}"] + [repr(r[c]) if c in r else "" for c in columns]
            f.write(",".join(cells) + "\n")
    mapping = {"time": {"column": "time_s", "unit": "s"},
               "signals": {c: ({"signal": t, "unit": u} if u else t)
                           for c, (t, u) in FLIGHT_COLUMNS.items()}}
    yaml_path = os.path.splitext(path)[0] + ".yaml"
    with open(yaml_path, "w", encoding="utf-8") as f:
        f.write(f"# mapping of {os.path.basename(path)} to the DBC (vsis-hil replay synth)\n")
        yaml.safe_dump(mapping, f, sort_keys=False)
    return yaml_path


def write_formats(frames: Sequence[can.Message], out_dir: str | os.PathLike, stem: str = "flight",
                  formats: Iterable[str] | None = None, protocol: Protocol | None = None
                  ) -> dict[str, str]:
    """Write ``frames`` in each of ``formats`` (default all of :data:`SYNTH_FORMATS`) under
    ``out_dir``; returns format -> path of the file to give to ``vsis-hil replay``.

    ``flight_csv`` also writes its mapping, ``<stem>.flight.yaml``; replay it with
    ``--mapping``.
    """
    from vsis_hil.replay.export import write_frames

    protocol = protocol or load_protocol()
    formats = list(formats) if formats is not None else list(SYNTH_FORMATS)
    unknown = [f for f in formats if f not in SYNTH_FORMATS]
    if unknown:
        raise ConfigError("formats", f"expected some of {', '.join(SYNTH_FORMATS)}, got {unknown[0]!r}")
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    written = {}
    for fmt in formats:
        path = os.path.join(out_dir, SYNTH_FORMATS[fmt].format(stem=stem))
        if fmt == "flight_csv":
            _flight_csv(frames, path, protocol)
        elif fmt == "csv":
            write_frames(frames, os.path.dirname(path), "csv", protocol)
        else:
            write_frames(frames, path, fmt, protocol)
        written[fmt] = path
    return written
