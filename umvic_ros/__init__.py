"""umvic_ros: UMVIC power-shaping control of series-elastic (flexible-joint) arms.

Layout (data flows one way):
  model/    URDF + SEA parameters -> gravity and its derivatives (pinocchio)
  control/  the UMVIC law, baselines, trajectories, contact trigger, gains (numpy only)
  sim/      MuJoCo series-elastic arm and worlds (no rclpy)
  nodes/    thin rclpy wrappers (the only place rclpy is imported)
"""

__version__ = "0.1.0"
