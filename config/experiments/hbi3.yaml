# HBI3 (paper section VI.E, Figs. 30-31): brushing past the horizontal bar at low speed with esp.
# hbi1 / hbi2: umvic slow / fast; hbi3 / hbi4: esp (the link-jerk-feedback stand-in for the
# paper's [20], frozen gains of config/controllers/esp.yaml) slow / fast. The four differ only in
# controller and period. Every controller gets the same trigger (config/umvic.yaml: 8 N,
# 60 samples, the contact set of e1/w1, the momentum observer; for esp the same factors of the
# hold's static link stiffness on its K_P, control/esp.py) and
# the same safety layer (umvic_ros/runtime/loop.py ControlLoop).
#
# Trajectory (predetermined pattern, "the same sinusoidal trajectory as the tracking
# experiments", here along world bar's nominal path s1 0.9 -> 0.6, e1 0.8 -> 0.5): homing 3 s
# from the start pose (f = 0) to f = 0.45 (s1 0.765, e1 0.665; the hand 2.3 cm short of the bar),
# settle 1 s, then s1 and e1 swing together along the path, f = 0.45 +- 0.45 (0.135 rad, phase
# pi: up first), period 10 s (slow) or 4 s (fast = x 0.4, as track_fast), fade-in 2 s: the hand
# crosses the bar region (f 0.5..0.78) going up and coming down.
description: brushing past the bar at low speed with esp
world: bar
duration: 14.0
mode: lockstep
controller: esp
seed: 0
sim: {truth_decimation: 10}
metrics: [task]
controller_params:
  trajectory:
    type: pattern
    home: [0.0, 0.765, 0.0, 0.665, 0.0, 0.0, 0.0]
    home_time: 3.0
    settle_time: 1.0
    pattern: [hold, sinusoid, hold, sinusoid, hold, hold, hold]
    amplitude: [0.0, 0.135, 0.0, 0.135, 0.0, 0.0, 0.0]
    period: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    phase: [0.0, 3.141592653589793, 0.0, 3.141592653589793, 0.0, 0.0, 0.0]
    fade_in: 2.0
  umvic:
    # The energy tank's budget (docs/decisions/energy-budget.md: reserve = the task's measured drawdown of
    # E_psi x 1.25, rounded up to 0.5 J): measured drawdown 0.68 J (hbi1), 0.82 J (hbi2), the stiffness
    # energy while the bar holds the hand (max V 0.56 J). esp (hbi3, hbi4) has no tank and ignores it.
    E_psi0: 1.5                # J, 1.25 x 0.82 J rounded up
    E_psi_max: 1.5             # J
