"""The one table that maps DBC signal names to the Python names the cores use.

DBC names stay in the DBC (CamelCase, as CAN tools show them); the cores speak snake_case with units.
``Crc`` and ``Counter`` of protected messages are handled by the E2E layer and never appear here.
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

#: bench node names as in the DBC (BU_), with their numeric node ids (heartbeat id = 0x700 + id)
NODE_IDS: dict[str, int] = {
    "CONTROLLER": 1, "SERVO_ELEV": 2, "SERVO_AIL": 3, "SERVO_RUD": 4, "PLANT": 5,
    "STICK": 6, "SP_PANEL": 7, "EXP_STATION": 8, "CLOCK": 9,
}

#: the SecOC authenticator frames (:mod:`vsis_hil.protocol.secoc`): ``<message>Auth`` follows each frame of ``<message>``
AUTHENTICATED_MESSAGES = ("SafetyPilotPanel", "ExperimenterTriggers", "SurfaceCmd", "VssSetting")
for _name in AUTHENTICATED_MESSAGES:
    SIGNAL_NAMES[f"{_name}Auth"] = {"Freshness": "freshness", "Mac": "mac"}

AXES = ("Elevator", "Aileron", "Rudder")
for _axis in AXES:
    SIGNAL_NAMES[f"{_axis}ServoStatus"] = dict(_SERVO_STATUS)
    SIGNAL_NAMES[f"{_axis}ServoAux"] = dict(_SERVO_AUX)
for _node in NODE_IDS:
    SIGNAL_NAMES[f"Heartbeat_{_node}"] = dict(_HEARTBEAT)

#: messages every deployment needs, per bus (the bench refuses to start without them)
REQUIRED_MESSAGES: dict[str, tuple[str, ...]] = {
    "fbw": ("Clock", "SafetyPilotPanel", "ExperimenterTriggers", "SurfaceCmd", "InterlockStatus",
            "ElevatorServoStatus", "AileronServoStatus", "ElevatorServoAux", "AileronServoAux",
            "Stick", "VssSetting", "VssSettingAck", "Heartbeat_CONTROLLER", "Heartbeat_SERVO_ELEV"),
    "sim": ("Clock", "SurfaceLoads", "MechControls", "SensorRates", "SensorAngAccel",
            "SensorAttitude", "SensorAirData", "SensorAirData2", "SensorLoadFactor", "Heartbeat_PLANT"),
}

#: VssSetting.SettingId values (mirrors the DBC value table)
SETTING_IDS: dict[str, int] = {
    "CAP": 1, "ZETA_Q": 2, "OMEGA_P": 3, "ZETA_P": 4, "STICK_GAIN_PITCH": 5, "STICK_GAIN_ROLL": 6,
    "STICK_DELAY": 7, "PCH": 8, "ACTUATOR_MODEL": 9, "CAPR_MODE": 10, "COMMIT": 255,
}
#: VssSettingAck.Status values
ACK_STATUS: dict[str, int] = {
    "STAGED": 0, "APPLIED": 1, "REJECTED_RANGE": 2, "REJECTED_UNKNOWN": 3, "REJECTED_STATE": 4,
    "REJECTED_E2E": 5,
}
#: Heartbeat NodeState values
NODE_STATES: dict[str, int] = {"INIT": 0, "WAITING": 1, "RUNNING": 2, "STOPPING": 3, "FAULT": 4}
