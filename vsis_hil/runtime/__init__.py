"""How time passes on the bench: one scheduler per time mode, over the nodes' tick interfaces.

- offline: :class:`~vsis_hil.nodes.offline.OfflineRouter` steps every node in turn as fast as it
  can (``run``), the frames routed in-process;
- lock-step (:mod:`vsis_hil.runtime.lockstep`): the clock node's frame per tick on real buses, one
  thread (or process) per node or every node on one thread (:class:`~vsis_hil.runtime.lockstep.LockstepExecutive`);
- real time (:mod:`vsis_hil.runtime.realtime`): the 1 ms loop on the monotonic clock, every node in
  one loop (:class:`~vsis_hil.runtime.realtime.RoutedExecutive`) or each node in its own.

:class:`~vsis_hil.runtime.busrunner.BusRunner` puts one node's logic on python-can buses and offers
the lock-step and real-time schedulers their tick interface. The node logics themselves
(:mod:`vsis_hil.nodes`) know no scheduler and no bus.
"""
