# Cessna Citation II (Model 550, PH-LAB): the TU Delft flight-dynamics course's derivative table
# ("Cit_par", DESIGN 2.3). Derivatives per rad, rates non-dimensional (q c/V, p b/2V, r b/2V,
# alpha-dot c/V, beta-dot b/V as in the course's asymmetric C1 matrix). Stability axes of the
# reference condition. The course's linear model uses these numbers at any flight condition,
# and so does our plant (sim_plant.aero): linearised at its trim it reproduces that model.
#
# The "global" section is used by the trim only (where the aircraft flies, not how it responds):
# CLa, CD0 and e are the course's; CL0, CLde, CL_max, Cm0 and the trim-tab derivatives are our
# assumptions (docs/plant.md).
name: citation2
description: Cessna Citation II (PH-LAB), TU Delft flight-dynamics course derivatives (Cit_par)
source: DESIGN 2.3 (TU Delft AE3212 course, Cit_par); global and tab terms are assumptions
aircraft:
  wing_area_m2: 30.00
  chord_m: 2.0569
  span_m: 15.911
  kx2: 0.019
  ky2: 1.3925
  kz2: 0.042
  kxz: 0.002
  mass_kg: 6000.0
symmetric:
  CXu: -0.02792
  CXa: 0.47966
  CXadot: 0.08330
  CXq: -0.28170
  CXde: -0.03728
  CZu: -0.37616
  CZa: -5.74340
  CZadot: -0.00350
  CZq: -5.66290
  CZde: -0.69612
  Cmu: 0.06990
  Cma: -0.5626
  Cmadot: 0.17800
  Cmq: -8.79415
  Cmde: -1.1642
  CZtab: -0.0700      # assumption: the tab's own lift, about a tenth of the elevator's
  Cmtab: -0.1164      # assumption: a tenth of Cmde
asymmetric:
  CYb: -0.7500
  CYbdot: 0.0
  CYp: -0.0304
  CYr: 0.8495
  CYda: -0.0400
  CYdr: 0.2300
  Clb: -0.10260
  Clp: -0.71085
  Clr: 0.23760
  Clda: -0.23088
  Cldr: 0.03440
  Cnb: 0.1348
  Cnbdot: 0.0
  Cnp: -0.0602
  Cnr: -0.2061
  Cnda: -0.0120
  Cndr: -0.0939
global:
  CL0: 0.10           # assumption: lift at zero fuselage angle of attack
  CLa: 5.084          # course
  CLde: 0.69612       # -CZde
  CD0: 0.04           # course
  oswald_e: 0.8       # course
  CL_max: 1.40        # assumption, clean configuration
  Cm0: 0.020          # assumption
