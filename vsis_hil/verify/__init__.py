"""Safety-interlock verification: the requirement table IL-01..IL-18, black-box over the bus.

Before a flight the servos must be shown not to engage against the rules and always to let go when
they must (DESIGN 2.2). This package checks that by speaking only the bus protocol, so the same run
verifies the servo emulator and, later, a real servo box:

* :mod:`~vsis_hil.verify.tester` plays every node around the servos and records what they say;
* :mod:`~vsis_hil.verify.faults` damages the tester's frames on the way out (CRC, counters,
  masquerade, drops, delays, rogue senders, error frames);
* :mod:`~vsis_hil.verify.scenarios` holds one scenario per requirement and the fault cases, run by
  :mod:`~vsis_hil.verify.suite` against a target of :mod:`~vsis_hil.verify.targets`;
* :mod:`~vsis_hil.verify.report` writes Markdown, JUnit XML and JSON;
* :mod:`~vsis_hil.verify.reference` (the table as an executable model) and
  :mod:`~vsis_hil.verify.mcdc` cover the decision logic itself.

``vsis-hil verify-interlocks`` (:mod:`vsis_hil.cli.verify_interlocks`) runs it; ``docs/verify.md`` describes
the scenarios, the timing windows and the measured times.
"""
