# A short free-space run for the test suite: bring-up and the first part of the homing move
# of config/umvic.yaml's trajectory, in the free world. Used by test/test_experiment_dds.py.
description: short free-space smoke run (bring-up, gains ramping in, start of homing)
world: free
duration: 1.0
mode: lockstep
seed: 0
