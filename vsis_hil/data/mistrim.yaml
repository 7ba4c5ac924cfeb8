# vsis-hil mistrim: the default scenario (4000 m, 110 m/s TAS, CAP 0.9, zeta_q 0.5, FULL, 60 s,
# rudder servo fitted) with the elevator tab trimmed at the condition's speed (90.5 m/s IAS) and
# the aircraft flown 10 m/s IAS faster, the paper's larger mistrim: the servo holds the tab's
# hinge moment from the start and the current band left for the task is off-centre. The paper's
# smaller mistrim: --set condition.mistrim_ias_m_s=5.
#
#   vsis-hil bench --config mistrim
condition:
  alt_m: 4000.0
  tas_m_s: 110.0
  mistrim_ias_m_s: 10.0
control:
  settings:
    cap: 0.9
    zeta_q: 0.5
servo:
  rudder: {}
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
