# World "free": the arm alone (tracking experiments track_slow/track_fast, compare_full_model,
# and the free-motion reference of the impact claim).
#
# Rule: no objects. Sensors as in every world (see sensors below): Baxter-class encoder
# resolution and SEA torque noise, the same numbers in all four worlds, chosen before any
# controller was run. Start pose = the "hanging forearm" pose shared by all worlds.
name: free
description: Baxter-class left arm, no obstacles.
rule: no objects; sensors and start pose identical to the other worlds.
start_pose: {left_s0: 0.0, left_s1: 0.9, left_e0: 0.0, left_e1: 0.8, left_w0: 0.0, left_w1: 0.0, left_w2: 0.0}
physics: {substeps: 2, integrator: implicitfast, gravity: [0.0, 0.0, -9.81]}
sensors:
  wrench_source: joint_torque_estimate   # Baxter has no wrist F/T; the paper's trigger used this estimate
  noise:        {q: 0.0, dq: 0.002, theta: 0.0, dtheta: 0.002, tau_s: 0.05, force: 0.0, torque: 0.0}
  quantisation: {q: 3.835e-4, dq: 0.0, theta: 3.835e-4, dtheta: 0.0, tau_s: 0.0, force: 0.0, torque: 0.0}
