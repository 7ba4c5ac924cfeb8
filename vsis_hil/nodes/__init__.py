"""Bench nodes: bus adapters around the pure cores, and the runners that drive them.

A node's logic (:class:`~vsis_hil.nodes.base.NodeLogic`) sees typed inputs (an
:class:`~vsis_hil.nodes.base.Inbox` of decoded, E2E-checked messages) and returns the messages to
send; it never touches a bus. Runners move frames: :mod:`~vsis_hil.nodes.runner` over python-can
buses in lock-step or real time, :mod:`~vsis_hil.nodes.offline` directly in one process. The same
logic runs under all three, which is why offline and lock-step runs agree.
"""
