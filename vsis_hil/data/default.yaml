# vsis-hil default scenario (DESIGN 2.1, issue "bench"): 4000 m, 110 m/s TAS, CAP 0.9, zeta_q 0.5,
# FULL model, pilot model at 2 rad/s crossover, rate-of-climb task, 60 s, lock-step over the
# embedded in-process buses (every node on one thread, taking turns with the clock). Every key not given here keeps the default `vsis-hil config show` prints.
condition:
  alt_m: 4000.0
  tas_m_s: 110.0
control:
  settings:
    cap: 0.9
    zeta_q: 0.5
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
