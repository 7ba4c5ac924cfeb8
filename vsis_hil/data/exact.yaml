# vsis-hil exact-following preset: the default scenario (4000 m, 110 m/s TAS, CAP 0.9, zeta_q 0.5,
# FULL, 60 s, rudder servo fitted) with the law tuned to give the pilot the requested CAP and damping rather than the
# paper's Table 1 gains (the default preset). Table 1's K_theta_ddot = 0.70 feeds forward only 70 %
# of the reference's acceleration (alone: CAP at 0.72-0.82 of the request), and pseudo-control
# hedging against the actuator model hedges the cable stretch of the torque-limited servos (about 6
# points more); the paper's eq. 13 form (indi.pch_form: eq13) hedges the synchronisation filter's
# lag as well and over-corrects (CAP 23-41 % low with K_theta_ddot 1.0). The actuator-model hedge
# through the reference states only (indi.pch_feedforward: unhedged) keeps CAP within 5 % but
# raises zeta 11-24 % below zeta 1. No hedging form keeps both, so the preset flies without it:
# K_theta_ddot 1.0 and PCH off (vsis-hil hq verify, CAP 0.9, 0.45, 0.25 at zeta 0.5 and
# 0.45 at zeta 0.15: CAP -2 to +6 %, zeta within 8 %;
# docs/hq.md). Without PCH the reference runs away from a saturated aircraft.
#
#   vsis-hil bench --config exact
#   vsis-hil hq verify --config exact
condition:
  alt_m: 4000.0
  tas_m_s: 110.0
control:
  gains:
    k_theta_ddot: 1.0
  settings:
    cap: 0.9
    zeta_q: 0.5
    pch: false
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
