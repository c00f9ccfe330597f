# World "bar_button": the bar of world "bar" (same rule, same numbers) plus a spring-loaded
# emergency button beyond it (bar_button_ic1..ic3). Rules (umvic_ros/sim/worlds.py, probe.py):
#
#   bar: exactly as config/worlds/bar.yaml (start pose, nominal path, bar section identical).
#   button position: at the END of the nominal path (button.pose = placement_path.to), pressed
#     along the hand tip's direction of motion there; the cap face sits so that at that pose
#     the hand's leading surface would be `overtravel` (3 cm) beyond the bottomed-out cap.
#   button mechanics: travel 8 mm (a mushroom-head emergency stop), preload 50 % of the press
#     force, latched `button_pressed` within 0.5 mm of bottoming out.
#   press force RULE (the only number chosen from a run, and that run is the FIXED-GAIN probe,
#     never a controller under test): with the cap made rigid, the probe (motor PD + gravity
#     compensation, umvic_ros/sim/probe.py) pushes the hand into it quasi-statically; F_lo / F_hi
#     = the true contact force (through the same 60-sample average) at the instant the norm of
#     the sensed 60-sample-averaged force crosses the sensitive / less sensitive trigger
#     threshold of `probe.trigger_thresholds_N` for good (stays above afterwards); the impact
#     transient at first touch is reported separately (`impact_sensed_peak_N`);
#     press_force = (F_lo + F_hi) / 2, rounded to 0.5 N. Figures of the run that fixed it are in
#     `probe.measured` (reproduce: python -m umvic_ros.sim.probe bar_button).
#     The thresholds are those of the IC2 (very sensitive) and IC3 (less sensitive) triggers;
#     experiments must use these same values for the rule to mean anything. 4 N: ~2x the
#     largest averaged wrench seen in free motion along the path (1.7 N in 3 s, free.yaml);
#     12 N: 3x that, and below the ~17 N the probe can push here before s1 saturates.
# Frozen before any controller was run; never changed to make a run come out right.
name: bar_button
description: The bar plus a spring-loaded emergency button beyond it, at the end of the upward path.
rule: bar as in world bar; button at the end of the nominal path; press force midway between the true forces at which a fixed-gain probe's sensed averaged wrench crosses the IC2 and IC3 trigger thresholds.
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
button:
  pose: {left_s1: 0.6, left_e1: 0.5}
  radius: 0.03
  travel: 0.008
  overtravel: 0.03
  press_force: 8.0           # N, by the rule above (probe: F_lo 3.99 N, F_hi 11.99 N -> 7.99 -> 8.0)
  preload_fraction: 0.5
  latch_tolerance: 0.0005
  mass: 0.02
  damping: 6.0              # Ns/m: critical for the cap (2 sqrt(k m)): latching depends on force, not on ringing
  housing: {depth: 0.04, half_width: 0.05}
  probe:
    trigger_thresholds_N: [4.0, 12.0]
    approach_fraction: 0.85   # probe starts at rest at this fraction of the nominal path (past the bar, no contact)
    push_fraction: 1.25       # and pushes quasi-statically to this fraction (beyond button.pose)
    duration: 12.0            # s, quintic time law (peak hand speed ~3.5 cm/s: quasi-static)
    hold: 1.0                 # s
    measured:                 # python -m umvic_ros.sim.probe bar_button (seed 0, rigid cap), 2026-12-12
      true_force_at_threshold_N: [3.99, 11.99]
      sustained_crossing_time_s: [4.4805, 5.8705]
      impact_sensed_peak_N: 2.142   # first touch (3.6555 s): below both thresholds
      max_true_force_N: 17.33
      press_force_rule_N: 8.0
      compliant_probe_presses: true # the same probe on the real button latches `pressed` (max 16.97 N)
