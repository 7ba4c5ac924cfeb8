# vsis-hil default scenario (DESIGN 2.1, issue "bench"): 4000 m, 110 m/s TAS, CAP 0.9, zeta_q 0.5,
# FULL model, pilot model at 2 rad/s crossover, rate-of-climb task, 60 s, lock-step over the
# embedded in-process buses (every node on one thread, taking turns with the clock). Every key not given here keeps the default `vsis-hil config show` prints.
# The paper's law is three-axis (eq. 5, 11, 20; the sideslip PI of eq. 12 on the rudder), so the
# rudder (yaw-damper) servo is fitted: its current band (2.02 A, about 3 deg of increment at the
# calibration point) is an assumption (docs/servo.md). `--config two_axis` flies the same scenario
# on the elevator and aileron servos alone (2-axis allocation, yaw left to the airframe).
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
  stick:
    source: pilot
    pitch:
      crossover_rad_s: 2.0
deployment:
  mode: lockstep
  placement: executive
