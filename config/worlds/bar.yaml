# World "bar": a fixed horizontal bar in the upward path of the hand (hbi1..hbi4; the bar of
# bar_button). Geometry by RULE from the arm's nominal path, computed in umvic_ros/sim/worlds.py
# with ArmModel.frame_pose (resolved numbers: `python -m umvic_ros.sim.export --describe --world bar`):
#
#   nominal path: straight joint-space line start_pose -> placement_path.to (s1 and e1 move the
#     forearm UP from hanging, e0 = w0 = 0, so the arm moves in the vertical plane normal to the
#     common s1/e1/w1 axis a);
#   P = W + point_on_hand (T - W) on the hand segment W (w1 axis) -> T (hand tip), at
#     contact_fraction of the path; bar axis = a made horizontal, through P + (r_bar + 0.04 m) n,
#     n = motion direction of P: the hand's distal part meets the bar at ~half the path while the
#     w1 axis passes beside it, so yielding at w1/e1 lets the hand brush past;
#   bar_passed latches when the left_wrist origin is beyond the bar along n (World.bar_passed):
#     "above the bar" in the direction the hand moves when it meets it. With Baxter's 50 Nm s1
#     limit and no S1 assist spring, a feasible "upward" move from the hanging forearm swings
#     the hand forward and up (g_s1 <= 35 Nm on this path, elbow bent >= 0.5 rad so the hand
#     Jacobian stays well conditioned for the wrench estimate), so n is not vertical.
#   Contact: rigid (solref 5 ms, MuJoCo default impedance), friction 0.3 (painted steel on the
#   robot's plastic covers), same in every world. Sensors identical to every world.
# Frozen before any controller was run; never changed to make a run come out right.
name: bar
description: Horizontal steel bar (r = 2 cm) across the upward path of the hand.
rule: bar axis horizontal and normal to the arm's plane of motion, touching the hand segment (85 % of the way from the w1 axis to the hand tip, i.e. its last 4 cm) at 50 % of the nominal upward path.
start_pose: {left_s0: 0.0, left_s1: 0.9, left_e0: 0.0, left_e1: 0.8, left_w0: 0.0, left_w1: 0.0, left_w2: 0.0}
placement_path:
  to: {left_s1: 0.6, left_e1: 0.5}
physics: {substeps: 2, integrator: implicitfast, gravity: [0.0, 0.0, -9.81]}
contact: {solref: [0.005, 1.0], solimp: [0.95, 0.99, 0.001, 0.5, 2.0], friction: [0.3, 0.005, 0.0001], condim: 3}
sensors:
  wrench_source: joint_torque_estimate   # Baxter has no wrist F/T; forearm contact with the bar must be seen
  noise:        {q: 0.0, dq: 0.002, theta: 0.0, dtheta: 0.002, tau_s: 0.05, force: 0.0, torque: 0.0}
  quantisation: {q: 3.835e-4, dq: 0.0, theta: 3.835e-4, dtheta: 0.0, tau_s: 0.0, force: 0.0, torque: 0.0}
bar:
  radius: 0.02
  length: 0.8
  contact_fraction: 0.5
  point_on_hand: 0.85
