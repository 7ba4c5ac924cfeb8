# Cessna Ce500 Citation I, landing configuration: the textbook set of the TU Delft flight-dynamics
# lecture notes (Mulder et al.), at V = 59.9 m/s, m = 4547.8 kg, mu_c = 102.7, mu_b = 15.5
# (density about 0.907 kg/m^3, ISA about 3000 m), CL = 1.136. The derivative values below are as
# they are reproduced in public course exercise code (the book's "Cit_par_book" data); we have not
# checked them against a copy of the notes themselves, so treat them as textbook-style values.
# Derivatives per rad, rates non-dimensional, stability axes, same layout as citation2.yaml.
#
# The "global" section is ours (the book gives only the linear model): a landing-flap lift curve
# with CL0 chosen so that alpha is about 4 deg at the book's CL, CD0 and e chosen so that
# CD at CL = 1.136 is about 0.11, consistent with the book's CXu = -0.22 ~ -2 CD; CL_max 1.9
# (approach at 1.3 Vs); the trim-tab terms as in citation2 (a tenth of the elevator's).
name: ce500_landing
description: Cessna Ce500 Citation I, landing configuration (TU Delft lecture notes, textbook set)
source: TU Delft flight-dynamics lecture notes (Mulder et al.), as reproduced in public course code; global and tab terms are assumptions
aircraft:
  wing_area_m2: 24.2
  chord_m: 2.022
  span_m: 13.36
  kx2: 0.012
  ky2: 0.980
  kz2: 0.037
  kxz: 0.002
  mass_kg: 4547.8
  thrust_max_per_engine_n: 9790.0   # P&W JT15D-1, 2200 lbf
symmetric:
  CXu: -0.2199
  CXa: 0.4653
  CXadot: 0.0
  CXq: 0.0
  CXde: 0.0
  CZu: -2.2720
  CZa: -5.1600
  CZadot: -1.4300
  CZq: -3.8600
  CZde: -0.6238
  Cmu: 0.0
  Cma: -0.4300
  Cmadot: -3.7000
  Cmq: -7.0400
  Cmde: -1.5530
  CZtab: -0.0624
  Cmtab: -0.1553
asymmetric:
  CYb: -0.9896
  CYbdot: 0.0
  CYp: -0.0870
  CYr: 0.4300
  CYda: 0.0
  CYdr: 0.3037
  Clb: -0.0772
  Clp: -0.3444
  Clr: 0.2800
  Clda: -0.2349
  Cldr: 0.0286
  Cnb: 0.1638
  Cnbdot: 0.0
  Cnp: -0.0108
  Cnr: -0.1930
  Cnda: 0.0286
  Cndr: -0.1261
global:
  CL0: 0.75
  CLa: 5.16
  CLde: 0.6238
  CD0: 0.04
  oswald_e: 0.8
  CL_max: 1.90
  Cm0: 0.10
