# Controller comparison (paper section VI.B, Fig. 7, extended): the paper compares UMVIC with the
# full-model controller of its ref. [20] using identical gains. Here: the comparator is
# "umvic_full_model" (the same UMVIC law with the full link-dynamics conversion,
# control/umvic/reference.py), run on track_slow's reference with exactly config/umvic.yaml's
# gains (the controllers share the gains section; esp has its own frozen gains,
# config/controllers/esp.yaml).
# The full comparison (umvic_report, umvic_ros/experiments/robustness.py NOMINAL + COMPARE) runs
# track_slow and track_fast with each of umvic, umvic_full_model, motor_pd and esp; this file
# is the single run `umvic_experiment compare_full_model` gives (the Fig. 7 comparator, slow).
description: the Fig. 7 comparator (umvic_full_model) on the slow tracking reference, same gains as umvic
world: free
duration: 18.0
mode: lockstep
controller: umvic_full_model
seed: 0
sim: {truth_decimation: 10}
metrics: [task]
