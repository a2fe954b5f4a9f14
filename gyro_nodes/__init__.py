"""Onboard estimation of the dynamic errors of gyroscopic instruments on a rolling ship.

The package has three layers, imported in one direction only:

- :mod:`gyro_nodes.core`, the science: roll processes, instrument models, theory and
  running estimators, in numpy and scipy, importable without ROS;
- :mod:`gyro_nodes.nodes`, thin ROS 2 (rclpy) nodes around the core;
- :mod:`msgs_util`, a sibling package with the message conversions and MCAP bags.

Importing this package does not import rclpy.
"""

__all__ = ['__version__']

__version__ = '0.1.0'
