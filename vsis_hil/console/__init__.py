"""The experimenter's console: a bus node (EXP_STATION) with a web page on localhost.

:mod:`.settings` is the settings contract the page edits (ranges from the law's
:class:`~vsis_hil.control.params.VssSettings`, ids from the DBC) and the staged transaction;
:mod:`.monitor` listens to every frame of the DBC on the buses and keeps what the page shows;
:mod:`.station` is the node logic that sends the experimenter's triggers and setting frames;
:mod:`.server` serves the page and its JSON/Server-Sent-Events API; :mod:`vsis_hil.cli.console` is
``vsis-hil console``.
"""
