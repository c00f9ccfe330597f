# pHRI, higher speed (paper section VI.C, Figs. 12-14): phri_slow (E's file, unchanged) with the
# sinusoid periods x 0.4 (the factor of track_fast), the same world (the person pushes at
# t = 5-7 s and 12-14 s), homing, trigger (config/umvic.yaml: 8 N, 60 samples, e1/w1 drop) 
# (18 s instead of phri_slow's 16 s, so that the restore after the second push: contact ends
# ~14 s, hold 0.5 s, gain ramp 2 s, is inside the run).
description: faster sinusoidal tracking while a simulated person pushes the forearm twice; the trigger drops e1/w1 stiffness
world: phri
duration: 18.0
mode: lockstep
controller: umvic
seed: 0
sim: {truth_decimation: 10}
metrics: [task]
controller_params:
  trajectory:
    type: pattern
    home: [0.0, 0.78, 0.0, 0.68, 0.0, 0.0, 0.0]
    home_time: 4.0
    settle_time: 0.5
    pattern: [hold, sinusoid, hold, sinusoid, hold, hold, hold]
    amplitude: [0.0, 0.03, 0.0, 0.03, 0.0, 0.0, 0.0]
    period: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0]
    phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    fade_in: 2.0
