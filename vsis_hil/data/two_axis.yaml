# vsis-hil elevator + aileron preset: the default scenario (4000 m, 110 m/s TAS, CAP 0.9, zeta_q
# 0.5, FULL, 60 s) without the rudder servo. The law then allocates its increment to the aileron
# and elevator alone (docs/control.md, 2-axis allocation), the sideslip controller (eq. 12) has no
# surface to act on and yaw is left to the airframe.
#
#   vsis-hil bench --config two_axis
#   vsis-hil hq verify --config two_axis
condition:
  alt_m: 4000.0
  tas_m_s: 110.0
control:
  settings:
    cap: 0.9
    zeta_q: 0.5
servo:
  rudder: null
scenario:
  duration_s: 60.0
  model: FULL
  stick:
    source: pilot
    pitch:
      crossover_rad_s: 2.0
deployment:
  mode: lockstep
  placement: executive
