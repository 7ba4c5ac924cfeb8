"""Bench nodes: bus adapters around the pure cores, and the in-process router.

A node's logic (:class:`~vsis_hil.nodes.base.NodeLogic`) sees typed inputs (an
:class:`~vsis_hil.nodes.base.Inbox` of decoded, E2E-checked messages) and returns the messages to
send; it never touches a bus and knows no scheduler. Frames move through
:class:`~vsis_hil.nodes.offline.OfflineRouter` directly in one process, or over python-can buses
through :class:`~vsis_hil.runtime.busrunner.BusRunner`; :mod:`vsis_hil.runtime` has the scheduler of
each time mode. The same logic runs under all of them, which is why offline and lock-step runs agree.
"""
