"""Helpers the tests share: rigs that drive a core or a bus, reference runs, and the test tiers.

Each is imported by its package path (``from tests.helpers.tiers import MULTICAST_OK``), never as a
bare top-level name.

- :mod:`.tiers`: which test tiers (multicast, SocketCAN, browser) this environment can run;
- :mod:`.interlock_rig`: one scenario per interlock requirement, for any interlock logic;
- :mod:`.servo_rig`: a servo axis against a linear hinge load, step responses;
- :mod:`.control_loop`: the control law closed around the plant, offline;
- :mod:`.verify`: the interlock verification suite run against the emulator;
- :mod:`.replay`: frame keys and relative times to compare recordings;
- :mod:`.other_sim`: a recording flown by a second flight simulator (JSBSim);
- :mod:`.socketcan_rig`: buses and short runs on vcan0/vcan1.
"""
