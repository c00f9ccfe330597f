# pHRI, slow (paper section VI.B, Figs. 9-15): slow sinusoidal tracking of s1 and e1 while a
# simulated person (world "phri") pushes the forearm twice (t = 5-7 s and 12-14 s). The contact
# trigger (section VI.C) drops e1 and w1 to the contact set while the window-averaged force exceeds the
# threshold and ramps them back after the hold time; tracking recovers after each push.
#
# Trajectory: from the world's start pose (the hanging forearm, f = 0 of its placement path)
# the arm homes in 4 s to f = 0.4 of that path (s1 0.78, e1 0.68: where the person's hand
# touches the forearm), settles 0.5 s, then s1 and e1 follow a slow 10 s sinusoid of 0.03 rad
# along the path, so the person meets the arm at every push. Gains, trigger and the rest:
# config/umvic.yaml (the paper's 8 N threshold and 60-sample window).
description: slow sinusoidal tracking while a simulated person pushes the forearm twice; the trigger drops e1/w1 stiffness
world: phri
duration: 16.0
mode: lockstep
controller: umvic
seed: 0
controller_params:
  trajectory:
    type: pattern
    home: [0.0, 0.78, 0.0, 0.68, 0.0, 0.0, 0.0]
    home_time: 4.0
    settle_time: 0.5
    pattern: [hold, sinusoid, hold, sinusoid, hold, hold, hold]
    amplitude: [0.0, 0.03, 0.0, 0.03, 0.0, 0.0, 0.0]
    period: [10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    fade_in: 2.0
