# vsis-hil roll task: the default scenario (4000 m, 110 m/s TAS, CAP 0.9, zeta_q 0.5, FULL, 60 s,
# rudder servo fitted) with the flight tests' bank captures instead of the rate-of-climb task:
# from 5 s the pilot captures 30 deg of bank to the right, reverses to 30 deg left every 10 s and
# holds the rate of climb at the trim's meanwhile (performance band +/-5 deg of bank). The roll
# pilot keeps its 0.5 rad/s crossover and flies each reversal as a planned manoeuvre (command lag
# 1 s, as the pitch pilot flies the climb and descent switches), so the reversal asks the aileron
# servo for its authority and the sideslip controller for coordination.
#
#   vsis-hil bench --config bank
condition:
  alt_m: 4000.0
  tas_m_s: 110.0
control:
  settings:
    cap: 0.9
    zeta_q: 0.5
servo:
  rudder: {}
scenario:
  duration_s: 60.0
  model: FULL
  task:
    kind: bank
    bank_deg: 30.0
    bank_band_deg: 5.0
  stick:
    source: pilot
    pitch:
      crossover_rad_s: 2.0
    roll:
      crossover_rad_s: 0.5
      command_lag_s: 1.0
deployment:
  mode: lockstep
  placement: executive
