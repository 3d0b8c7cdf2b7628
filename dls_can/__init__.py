"""dls-can: real-time driving-load torque estimation from CAN bus signals.

A 4-state linear observer (Kim, Hong and Yi) on transmission output and wheel speed, fed by an
estimated turbine torque, with the DBC signal layer, a 10 ms loop, log replay and a virtual bench.
"""

from dls_can.version import __version__

__all__ = ["__version__"]
