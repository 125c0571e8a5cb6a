"""dpc — dynamic pose correction of industrial robots.

The engine (this package) knows no device: trackers, robots, controllers and
registrars come from plugins (see :mod:`dpc.plugin`). Units are millimetres and
degrees at every interface; radians only inside code.
"""

__version__ = "0.1.0"
