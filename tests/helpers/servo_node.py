"""What the servo node's rigs send it: a trimmed aircraft at 4000 m, the crew's stations as held."""

from __future__ import annotations

from vsis_hil.protocol.contract import NodeState


def servo_node_values(name: str, *, sp_held: bool, exp_held: bool, hands_on: bool) -> dict:
    """The values of message ``name`` for the servo node: both triggers of each station as held,
    the stick centred with the hand on or off, the controller running and commanding trim, the
    plant trimmed at 4000 m without hinge load."""
    if name == "SafetyPilotPanel":
        h = int(sp_held)
        return {"trigger_pitch": h, "trigger_roll": h, "disconnect": 0, "column_force_n": 0.0, "wheel_force_n": 0.0}
    if name == "ExperimenterTriggers":
        h = int(exp_held)
        return {"trigger_pitch": h, "trigger_roll": h, "fault_reset": 0}
    if name == "Stick":
        return {"pitch_deg": 0.0, "roll_deg": 0.0, "hands_on": int(hands_on)}
    if name == "Heartbeat_CONTROLLER":
        return {"node_state": int(NodeState.RUNNING)}
    if name == "SurfaceCmd":
        return {"de_cmd_rad": -0.0116, "da_cmd_rad": 0.0, "dr_cmd_rad": 0.0}
    if name == "MechControls":
        return {"de_mech_rad": -0.0116, "da_mech_rad": 0.0, "dr_mech_rad": 0.0}
    if name == "SensorAirData2":
        return {"ias_m_s": 90.5, "alt_m": 4000.0, "roc_m_s": 0.0}
    return {"he_nm": 0.0, "ha_nm": 0.0, "hr_nm": 0.0}
