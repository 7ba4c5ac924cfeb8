"""The one table that maps DBC signal names to the Python names the cores use.

DBC names stay in the DBC (CamelCase, as CAN tools show them); the cores speak snake_case with units.
:func:`python_name` is the one lookup: the bench's chosen name from :data:`SIGNAL_NAMES` (the
message's own table, or its family's: every ``Heartbeat_<node>``, every ``<message>Auth``), else the
DBC name in snake case with its unit (``PitchTrim`` in ``rad`` is ``pitch_trim_rad``), so a signal
added to the DBC has a Python name without an edit here. ``Crc`` and ``Counter`` of protected
messages are handled by the E2E layer and never appear here.

Everything else the bus defines (ids, nodes, cycles, value tables) is read from the DBC by
:mod:`vsis_hil.protocol.contract`.
"""

from __future__ import annotations

#: message name -> {DBC signal name: Python name}
SIGNAL_NAMES: dict[str, dict[str, str]] = {
    "Clock": {"Tick": "tick"},
    "ClockAck": {"NodeId": "node_id", "Tick": "tick", "Frames": "frames"},
    "SafetyPilotPanel": {
        "TriggerPitch": "trigger_pitch", "TriggerRoll": "trigger_roll", "Disconnect": "disconnect",
        "ColumnForce": "column_force_n", "WheelForce": "wheel_force_n",
    },
    "ExperimenterTriggers": {
        "TriggerPitch": "trigger_pitch", "TriggerRoll": "trigger_roll", "FaultReset": "fault_reset",
    },
    "SurfaceCmd": {"ElevatorCmd": "de_cmd_rad", "AileronCmd": "da_cmd_rad", "RudderCmd": "dr_cmd_rad"},
    "InterlockStatus": {
        "State": "state", "Reason": "reason", "ArmedPitch": "armed_pitch", "ArmedRoll": "armed_roll",
        "FaultLatched": "fault_latched", "EventCount": "event_count",
    },
    "Stick": {"PitchStick": "pitch_deg", "RollStick": "roll_deg", "HandsOn": "hands_on"},
    "VssSetting": {"SettingId": "setting_id", "Value": "value", "Sequence": "sequence"},
    "VssSettingAck": {"SettingId": "setting_id", "Status": "status", "Sequence": "sequence"},
    "SurfaceLoads": {"ElevatorHinge": "he_nm", "AileronHinge": "ha_nm", "RudderHinge": "hr_nm"},
    "MechControls": {"ElevatorMech": "de_mech_rad", "AileronMech": "da_mech_rad", "RudderMech": "dr_mech_rad"},
    "SensorRates": {"P": "p_rad_s", "Q": "q_rad_s", "R": "r_rad_s"},
    "SensorAngAccel": {"PDot": "p_dot_rad_s2", "QDot": "q_dot_rad_s2", "RDot": "r_dot_rad_s2"},
    "SensorAttitude": {"Phi": "phi_rad", "Theta": "theta_rad", "Psi": "psi_rad"},
    "SensorAirData": {"Tas": "tas_m_s", "Alpha": "alpha_rad", "Beta": "beta_rad"},
    "SensorAirData2": {"Ias": "ias_m_s", "Altitude": "alt_m", "Roc": "roc_m_s"},
    "SensorLoadFactor": {"Nx": "nx_g", "Ny": "ny_g", "Nz": "nz_g"},
}

_SERVO_STATUS = {
    "SurfacePos": "surface_rad", "ServoPos": "servo_rad", "Current": "current_a",
    "Engaged": "engaged", "Active": "active", "Saturated": "saturated",
    "TorqueLimited": "torque_limited", "Fault": "fault", "ReductionActive": "reduction_active",
}
_SERVO_AUX = {
    "HeadroomUpCurrent": "headroom_up_a", "HeadroomDownCurrent": "headroom_down_a",
    "HeadroomUpAngle": "headroom_up_rad", "HeadroomDownAngle": "headroom_down_rad",
    "CurrentLimit": "i_max_a", "ActuatorModel": "actuator_model",
}
_HEARTBEAT = {"NodeState": "node_state"}
_AUTH = {"Freshness": "freshness", "Mac": "mac"}

#: the SecOC authenticator frames (:mod:`vsis_hil.protocol.secoc`): ``<message>Auth`` follows each frame of ``<message>``
AUTHENTICATED_MESSAGES = ("SafetyPilotPanel", "ExperimenterTriggers", "SurfaceCmd", "VssSetting")
for _name in AUTHENTICATED_MESSAGES:
    SIGNAL_NAMES[f"{_name}Auth"] = dict(_AUTH)

AXES = ("Elevator", "Aileron", "Rudder")
for _axis in AXES:
    SIGNAL_NAMES[f"{_axis}ServoStatus"] = dict(_SERVO_STATUS)
    SIGNAL_NAMES[f"{_axis}ServoAux"] = dict(_SERVO_AUX)

#: the table of a family of messages, by name prefix (one heartbeat message per DBC node)
FAMILY_NAMES: dict[str, dict[str, str]] = {"Heartbeat_": _HEARTBEAT}


def signal_table(message: str) -> dict[str, str]:
    """The chosen Python names of ``message``'s signals (DBC name -> Python name), possibly empty."""
    table = SIGNAL_NAMES.get(message)
    if table is not None:
        return table
    for prefix, family in FAMILY_NAMES.items():
        if message.startswith(prefix):
            return family
    return {}


def _snake(name: str) -> str:
    out = []
    for i, ch in enumerate(name):
        if ch.isupper() and i and (not name[i - 1].isupper() or (i + 1 < len(name) and name[i + 1].islower())):
            out.append("_")
        out.append(ch.lower())
    return "".join(out).replace("__", "_")


def _unit_suffix(unit: str) -> str:
    text = unit.strip().lower().replace("/", "_").replace("^", "").replace(".", "").replace(" ", "_")
    return "".join(ch for ch in text if ch.isalnum() or ch == "_").strip("_")


def python_name(message: str, signal: str, unit: str = "") -> str:
    """The Python name of DBC signal ``message.signal``: the table's, else ``snake_case`` of the
    DBC name with the unit appended (``rad/s^2`` as ``rad_s2``, ``N.m`` as ``nm``)."""
    chosen = signal_table(message).get(signal)
    if chosen is not None:
        return chosen
    name = _snake(signal)
    suffix = _unit_suffix(unit)
    return f"{name}_{suffix}" if suffix and not name.endswith(f"_{suffix}") else name


#: messages every deployment needs, per bus (the bench refuses to start without them)
REQUIRED_MESSAGES: dict[str, tuple[str, ...]] = {
    "fbw": ("Clock", "SafetyPilotPanel", "ExperimenterTriggers", "SurfaceCmd", "InterlockStatus",
            "ElevatorServoStatus", "AileronServoStatus", "ElevatorServoAux", "AileronServoAux",
            "Stick", "VssSetting", "VssSettingAck", "Heartbeat_CONTROLLER", "Heartbeat_SERVO_ELEV"),
    "sim": ("Clock", "SurfaceLoads", "MechControls", "SensorRates", "SensorAngAccel",
            "SensorAttitude", "SensorAirData", "SensorAirData2", "SensorLoadFactor", "Heartbeat_PLANT"),
}
