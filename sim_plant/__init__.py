"""The simulated aircraft: a Citation II 6-DOF with trim, linearisation, hinge moments and sensors.

Modules: :mod:`~sim_plant.params` (configuration), :mod:`~sim_plant.coefficients` (coefficient-set
files in ``sim_plant/data``), :mod:`~sim_plant.atmosphere` (ISA, airspeeds), :mod:`~sim_plant.eom`
(the equations of motion, the pure core), :mod:`~sim_plant.hinge`, :mod:`~sim_plant.trim`,
:mod:`~sim_plant.linearise`, :mod:`~sim_plant.sensors`, :mod:`~sim_plant.turbulence`,
:mod:`~sim_plant.simulator` (the stateful wrapper a node drives), :mod:`~sim_plant.batch`
(N aircraft at once). The command line (``vsis-hil plant``) is :mod:`vsis_hil.cli.plant`. See docs/plant.md.
"""
