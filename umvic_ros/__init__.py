"""umvic_ros: UMVIC power-shaping control of series-elastic (flexible-joint) arms.

Layout (lowest first: a folder imports only the folders listed before it; ``paths`` is below
all of them):
  model/        URDF + SEA parameters -> gravity and its derivatives (pinocchio)
  control/      the UMVIC law, baselines, trajectories, contact trigger, gains (numpy, pinocchio)
  params/       the parameter schema (schema.yaml), its loader, typed sections, runtime updates
  runtime/      the ROS-free control loop: inputs and guards, safety states, external reference,
                topic names and QoS, signals
  sim/          MuJoCo series-elastic arm, worlds, sensors, faults, lockstep cycle (no rclpy)
  bags/         rosbag2 bags of runs (rosbags; no rclpy)
  nodes/        thin rclpy nodes (the only place rclpy is imported)
  plots/        paper-style figures of a recorded run
  experiments/  experiment runner, metrics, the paper's claims
  report/       the claims report (table + figures)
  bench/        benchmarks that print figures (``umvic_bench``)
"""

__version__ = "0.1.0"
