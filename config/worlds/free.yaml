# World "free": the arm alone (tracking experiments track_slow/track_fast, compare_full_model,
# and the free-motion reference of the impact claim).
#
# Rule: no objects. Sensors identical in all four worlds, chosen before any controller was run.
# They are ESTIMATES (the reference file publishes no sensor figures): q and theta quantised at
# 14 bits per turn (2 pi / 16384 = 3.835e-4 rad), velocity noise 0.002 rad/s, SEA torque
# noise 0.05 Nm per sample. With these, the norm of the 60-sample averaged joint-torque
# wrench estimate is <= 0.7 N (median 0.24 N) when the fixed-gain probe moves along the
# nominal path in 6 s, <= 1.7 N in 3 s (measured): the trigger thresholds must sit above that.
# Start pose = the "hanging forearm" pose shared by all worlds (s1 0.9, e1 0.8: upper arm 52
# deg below horizontal, forearm near vertical; |g_s1| = 17 Nm, far from the 50 Nm limit).
name: free
description: Baxter-class left arm, no obstacles.
rule: no objects; sensors and start pose identical to the other worlds.
start_pose: {left_s0: 0.0, left_s1: 0.9, left_e0: 0.0, left_e1: 0.8, left_w0: 0.0, left_w1: 0.0, left_w2: 0.0}
physics: {substeps: 2, integrator: implicitfast, gravity: [0.0, 0.0, -9.81]}
sensors:
  wrench_source: joint_torque_estimate   # Baxter has no wrist F/T; the paper's trigger used this estimate
  noise:        {q: 0.0, dq: 0.002, theta: 0.0, dtheta: 0.002, tau_s: 0.05, force: 0.0, torque: 0.0}
  quantisation: {q: 3.835e-4, dq: 0.0, theta: 3.835e-4, dtheta: 0.0, tau_s: 0.0, force: 0.0, torque: 0.0}
