"""amsipd: real-time configuration-optimizing control of redundant arms by AMSIP (Avoidance
Manipulability Shape Index with Potential), preview control and a 1-step GA."""

__version__ = "0.1.0"
