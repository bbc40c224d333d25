"""The drone interface and its adapters (simulator now; MAVLink and Tello later).

The control center only ever talks to :class:`swarmscan.drones.interface.Drone`; what it receives
are :mod:`swarmscan.drones.messages` types, which have no field for a true pose by construction.
"""
