"""dpc_ctrack — the Creaform C-Track tracker plugin of dpc.

The C-Track is read through the ``dpc-ctrack/1`` stream (newline-delimited JSON
over TCP, documented in this package's ``README.md``) that a small bridge next to
VXelements sends, or from recordings. Modules: ``protocol`` (parse, validate,
encode), ``stream`` (TCP client, statistics), ``tracker`` (the dpc Tracker: stale
data, visibility, dynamic referencing), ``recording`` (record, load, CSV import,
replay), ``emulator`` and ``noise_model`` (the simulated C-Track), ``analysis``
(thesis §3.4 noise analysis), ``cli`` (``dpc record``, ``dpc emulate ctrack``,
``dpc noise``), ``testing`` (a scripted fake bridge), ``plugin`` (the hooks).
"""
