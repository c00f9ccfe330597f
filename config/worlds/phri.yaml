# World "phri": a simulated person pushing the forearm at scripted times (phri_slow, phri_fast).
# Rule (umvic_ros/sim/worlds.py):
#   the person's hand is a mocap-driven capsule (r = 4 cm, 15 cm long, axis = the arm's bend
#   axis, horizontal) touching the middle of the forearm (midpoint of left_upper_forearm ->
#   w1 axis) at `contact_fraction` of the nominal path (start_pose -> placement_path.to, the
#   same hanging-forearm start and upward path as the bar worlds), on the side the forearm
#   moves towards when it goes DOWN that path (the arm moving down meets the person, paper
#   Fig. 8); it waits `retract` away, and during each scripted push moves (cosine ramp
#   `ramp_time`) to `push_depth` beyond touching, pushing the forearm back up the path as a
#   palm would, then withdraws.
#   Softness: contact solref [-1000, -40] = 1 kN/m, 40 Ns/m (soft tissue of a palm/forearm,
#   order of magnitude), so a 2 cm push against a rigidly held arm gives ~20 N, above the
#   trigger thresholds of the paper's pHRI runs and far below injury levels.
#   Push times: two pushes of 2 s, at 5 s and at 12 s (after homing/gain ramp-up, within a
#   20 s run), the same for the slow and the fast run. Sensors identical to every world.
# Frozen before any controller was run; never changed to make a run come out right.
name: phri
description: A simulated person's hand pushes the forearm up twice (t = 5 s and 12 s, 2 s each).
rule: person's soft hand against the mid-forearm (the side it moves towards going down) at 40 % of the nominal path, retracted 15 cm, pushing 2 cm beyond touching during scripted windows.
start_pose: {left_s0: 0.0, left_s1: 0.9, left_e0: 0.0, left_e1: 0.8, left_w0: 0.0, left_w1: 0.0, left_w2: 0.0}
placement_path:
  to: {left_s1: 0.6, left_e1: 0.5}
physics: {substeps: 2, integrator: implicitfast, gravity: [0.0, 0.0, -9.81]}
contact: {solref: [0.005, 1.0], solimp: [0.95, 0.99, 0.001, 0.5, 2.0], friction: [0.3, 0.005, 0.0001], condim: 3}
sensors:
  wrench_source: joint_torque_estimate   # Baxter has no wrist F/T; the person pushes the forearm, which a hand F/T never sees
  noise:        {q: 0.0, dq: 0.002, theta: 0.0, dtheta: 0.002, tau_s: 0.05, force: 0.0, torque: 0.0}
  quantisation: {q: 3.835e-4, dq: 0.0, theta: 3.835e-4, dtheta: 0.0, tau_s: 0.0, force: 0.0, torque: 0.0}
person:
  radius: 0.04
  length: 0.15
  contact_fraction: 0.4
  push_depth: 0.02
  retract: 0.15
  ramp_time: 1.0            # s: 17 cm approach, peak hand speed ~0.27 m/s (a push, not a slap)
  pushes:
    - {start: 5.0, duration: 2.0}
    - {start: 12.0, duration: 2.0}
  contact: {solref: [-1000.0, -40.0], solimp: [0.95, 0.99, 0.001, 0.5, 2.0], friction: [0.5, 0.005, 0.0001], condim: 3}
