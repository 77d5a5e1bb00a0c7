"""carfuse: identification and indirect feedforward Kalman-filter localisation of car-like robots.

Reproduces Aminian & Khayatian, *Positioning a Four-Wheeled Autonomous Vehicle using
Sensor Fusion* (Shiraz University, 2009) and extends it to recorded ROS 2 logs.
See ``docs/contracts.md`` for the interfaces between the stages.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
