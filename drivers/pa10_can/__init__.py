"""The PA10 on a CAN bus: the ``pa10_can`` arm driver, the protocol (``pa10.dbc``,
PROTOCOL.md) and the servo simulator (``pa10-servo-sim``). Imports hal, python-can and cantools
only (the ``can`` extra)."""

from .driver import Pa10CanDriver
from .servos import ServoSim

__all__ = ["Pa10CanDriver", "ServoSim"]
