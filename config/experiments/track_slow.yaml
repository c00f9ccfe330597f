# Tracking, slow (paper section VI.B, Figs. 3-4): free motion, config/umvic.yaml's trajectory as
# shipped (the paper's "slow" reference): homing 5 s from the world's start pose to
# config/umvic.yaml's home, 2 s settle while the gains ramp in ("after moving to a homing
# position, the arm's proportional gains are increased and remain constant throughout"), then
# s1 and e1 follow sinusoids (0.2 rad / 10 s, 0.3 rad / 8 s) and w1 ramps to a constant (0.9 rad
# in 4 s). Everything else (gains, p_d, trigger: no contact in this world) is config/umvic.yaml.
# The controller comparison (compare_full_model, Fig. 7) re-runs this file and track_fast with
# --controller umvic_full_model | motor_pd | esp.
description: free-motion tracking, the paper's slow reference (s1, e1 sinusoids; w1 ramps to a constant)
world: free
duration: 18.0
mode: lockstep
controller: umvic
seed: 0
sim: {truth_decimation: 10}
metrics: [task]
