"""SwarmScan: centralized multi-drone 3D building reconstruction.

Layers (imports point one way): geometry -> planning / sim / perception / drones -> center / recon /
evaluation -> cli. See DESIGN.md in the shared folder and README.md.
"""

__version__ = "0.1.0"
