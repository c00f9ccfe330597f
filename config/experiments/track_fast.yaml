# Tracking, faster (paper section VI.B, Figs. 5-6): track_slow's trajectory with every sinusoid
# period x 0.4 (s1 4 s, e1 3.2 s: 2.5x the joint speeds), the same homing, gains and impact
# profile ("the same impedance profile is used for the faster experiment"), the same p_d bounds
# (Fig. 6: tau_PSS stays inside p_d). The same factor 0.4 defines every "fast" file here
# (phri_fast, hbi2, hbi4) and the ESP scan of config/controllers/esp.yaml.
description: free-motion tracking, the faster reference (sinusoid periods x 0.4)
world: free
duration: 15.0
mode: lockstep
controller: umvic
seed: 0
sim: {truth_decimation: 10}
metrics: [task]
controller_params:
  trajectory:
    period: [4.0, 4.0, 4.0, 3.2, 4.0, 4.0, 4.0]
