# Bar and button (paper section VI.D), IC1: fixed high gains (no trigger), Figs. 20-21. Paper: the arm cannot get past the bar.
# bar_button_ic1/ic2/ic3 differ ONLY in the trigger keys (test/test_experiments_families.py checks it).
#
# Trajectory 1 (predetermined, waypoints, from the world's start pose = the hanging forearm,
# f = 0 of the world's nominal path s1 0.9 -> 0.6, e1 0.8 -> 0.5): hold 2 s while the gains ramp
# in, then a C4 rest-to-rest move in 4 s to f = 0.85 (s1 0.645, e1 0.545), where the wrist is
# beyond the bar (the hand's nominal path crosses the bar for f in 0.5..0.78; the wrist origin
# passes it at f = 0.675). Switch (control/task.py): at the first control step where the
# controller's FK of the MEASURED q (ArmModel.frame_pose, left_wrist) satisfies the world's
# bar_passed rule (p - c) . n > r, with c, n, r = the bar of config/worlds/bar_button.yaml as
# resolved by umvic_ros/sim/worlds.py (the test checks these numbers against it),
# trajectory 2 (predetermined): from the reference at the switch to the button pose (f = 1,
# s1 0.6, e1 0.5: world bar_button button.pose) in 3 s, blended in over 0.5 s. Neither is
# modified during the run. The button asks for the push: its cap face sits 3.8 cm short of
# where the reference puts the hand (travel 8 mm + overtravel 3 cm, by the world's rule).
# Gains, p_d and the other trigger keys (60 samples, 0.5 s hold, 0.8 hysteresis, the contact set
# trigger.contact, the momentum observer as the force source): config/umvic.yaml, unchanged.
description: "bar then button, fixed high gains (no trigger)"
world: bar_button
duration: 11.0
mode: lockstep
controller: umvic
seed: 0
sim: {truth_decimation: 10}
metrics: [task]
controller_params:
  trajectory:
    type: waypoints
    waypoint_times: [2.0, 6.0]
    waypoints: [0.0, 0.9, 0.0, 0.8, 0.0, 0.0, 0.0,
                0.0, 0.645, 0.0, 0.545, 0.0, 0.0, 0.0]
  task:
    enabled: true
    frame: left_wrist
    bar_center: [0.374597, 0.569599, -0.479496]
    bar_normal: [0.682394, 0.682396, 0.262056]
    bar_radius: 0.02
    then:
      waypoints: [0.0, 0.6, 0.0, 0.5, 0.0, 0.0, 0.0]
      waypoint_times: [3.0]
      blend_time: 0.5
  umvic:
    # The energy tank's budget (docs/decisions/energy-budget.md: reserve = the task's measured drawdown of
    # E_psi x 1.25, rounded up to 0.5 J). The reference runs on while the bar blocks the arm, so V becomes
    # the stiffness energy 0.5 q_ES^T K_PJ q_ES: measured drawdown 4.80 J (IC1, nominal gains throughout),
    # 0.53 J (IC2, IC3: the soft contact set; max V 4.69 / 0.43 J). One budget for the family, IC1's;
    # config/umvic.yaml's 1 J would leave IC1's floor acting.
    E_psi0: 6.5                # J, 1.25 x 4.80 J rounded up
    E_psi_max: 6.5             # J
  trigger:
    enabled: false             # IC1: fixed high gains (the trigger never changes the gains)
