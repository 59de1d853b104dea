"""Offline planning: duct model, deposition and interlacing, ring paths, the robot, IK, the plan file.

Nothing here talks to a bus or a network.
"""

__version__ = "0.1.0"
