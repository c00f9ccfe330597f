"""Control: the UMVIC law, the comparison controllers, trajectories, the contact trigger, gains.

numpy and pinocchio only (no rclpy, no mujoco). ``interface`` holds the types every controller
takes and returns, ``factory`` the table of controllers by name; ``umvic/`` the law, ``gains/``
the gain schedule and its validation, ``esp`` the ESP baseline, ``trajectory`` and ``task`` the
references, ``trigger`` the contact trigger of section VI.C.
"""
