# Parameters of the umvic_controller node:
#   ros2 run umvic_ros umvic_controller --ros-args --params-file config/umvic.yaml
# Validated by umvic_ros.params.loader.load_config against umvic_ros/params/schema.yaml (unknown
# keys, wrong types/lengths, NaN/inf, out-of-range values and unsafe gain sets are refused with
# the dotted key and the reason).
# Per-joint arrays are in the order of `joints`. Units: rad, s, Nm, Nm/rad, Nms/rad, J, N.
# Write floats with a decimal point (2.0, not 2): ROS declares a parameter's type from the file.
umvic_controller:
  ros__parameters:
    # order of torque_command and of every per-joint array below (a permutation of the model's joints)
    joints: [left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2]
    # umvic | umvic_full_model (paper's Fig. 7 comparator) | motor_pd (ablation) | esp (baseline)
    controller: umvic
    gains:
      # Motor position gain K_PM (eq. 5). The design note's example is 100 relative to K = 843;
      # 200 / 40 stiffen the motor loop (motor-side resonance sqrt((K + K_PM)/J): 15.5 / 19.2 Hz).
      K_PM: [200.0, 200.0, 200.0, 200.0, 40.0, 40.0, 40.0]
      # Motor damping gain K_DM: damping ratio (D + K_DM) / (2 sqrt((K + K_PM) J)) ~ 0.75 (shoulder/elbow)
      # and ~ 0.67 (wrist). 10 / 2 (ratios 0.5 / 0.46) left a 5 Nm e1 + 1 Nm w1 load at home settling
      # only after 3.24 s (max |q'| 1.7e-4 rad/s over 3-5 s, test/test_umvic_tank.py); 15 / 3: 2.55 s.
      # Free motion (track_slow / track_fast): RMS error within 1 % (docs/decisions/energy-tank.md).
      K_DM: [15.0, 15.0, 15.0, 15.0, 3.0, 3.0, 3.0]
      # Link position gain K_PJ: inside the paper's sufficient band (29), 4 K K_PM > (K_PJ - K)^2,
      # i.e. 22 < K_PJ < 1664 (K = 843, K_PM = 200) and 50 < K_PJ < 450 (K = 250, K_PM = 40).
      # Measured on the simulator (world free, the slow trajectory below, umvic, 10 s of tracking):
      # RMS error 1.6-2.0 mrad per joint; 150/60: 1.5-2.1 (no clear difference); 500/120 was
      # worse, 2.3-3.5 (the PSS must cancel the K_PJ terms' power; its noise-driven torque grows).
      K_PJ: [300.0, 300.0, 300.0, 300.0, 80.0, 80.0, 80.0]
      # Link damping gain K_DJ (a_v1 K_DJ q_E'; its power is cancelled by the PSS, eq. 17). 5 keeps
      # the pHRI overshoot after a push release at 0.21 of the deflection (criterion 0.3); 30 on
      # s1 / e1 damps the 1.83 Hz s1-e1 link mode further (docs/decisions/contact-impedance.md).
      K_DJ: [5.0, 5.0, 5.0, 5.0, 1.0, 1.0, 1.0]
      ramp_time: 2.0          # s, every gain increase ramps (quintic smoothstep) over this time
      initial_scale: 0.25     # at bring-up the gains start at 0.25 x the values above and ramp in; the
                              # initial set must pass the hold check too (it fails below 0.119 x)
      rest_velocity: 0.01     # rad/s, th_E' ~ 0 below this (max over joints): K_PM/K_PJ ramps suspend
                              # (Theorem 2); ~5x the simulated 0.002 rad/s motor velocity noise
      rest_error: 0.002       # rad, a joint with |th_E|, |q_ES| below this may ramp at rest (V.C)
    umvic:
      conversion: simplified  # simplified (9, 32, 33; a_v1 always, a_vs = 1) | switching | linear_c0 | full_model
      # min_norm_reg: th_e' p / (|th_e'|^2 + reg^2), Lipschitz in th_e' so the loop has a rest state (the
      # shortfall is the tank's) | the exact forms paper (16), min_norm, sign_l1 (bang-bang under p_d)
      pss_distribution: min_norm_reg
      pss_reg: 1.0            # rad/s; 0.03 / 0.1 / 0.3 leave the PSS at its bound (docs/decisions/pss-distribution.md)
      p_d: [10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 3.0]   # Nm, bound on |tau_PSS_i| (0.2 x the torque limits)
      # The energy tank (control/umvic/tank.py, docs/decisions/energy-tank.md): filled by the power the
      # law's damping dissipates, it pays what the bounded PSS does not deliver, so that V + E_psi never
      # rises beyond the port work; the budget is what the law may put into the arm beyond that.
      E_psi0: 1.0             # J, the budget: free motion and pHRI need 0.14-0.28 J (docs/decisions/energy-budget.md);
                              # an experiment that needs more states its own (bar_button_ic*, hbi*)
      E_psi_max: 1.0          # J, upper bound of the tank (inflow beyond it is spilled, counted)
      tank_inflow: true       # credit the dissipation sigma Psi_c = sigma (q'^T D_c q' + th_e'^T (D_c + K_DM) th_e')
      tank_D_c_fraction: 1.0  # D_c = 1.0 x the model's D (config/sea_arm.yaml): the plant must dissipate at least that
      tank_floor: gamma_pss   # tank about to go below 0: link terms x gamma, then the sign_l1 PSS (counted: floor_steps)
      tank_ledger: held_command   # the power of the command actually held (the node hands back what it sent)
    trajectory:
      # The paper's Fig. 3 ("slow"): after homing, s1 and e1 track sinusoids and w1 ramps to a
      # constant. |g_s1(q_d)| stays <= 40 Nm (checked at load and by the tests).
      type: pattern           # pattern (per-joint hold | sinusoid | ramp) | waypoints
      home: [0.0, 0.3, 0.0, 1.7, 0.0, 0.3, 0.0]      # rad, homing pose (C4 move from the measured pose)
      home_time: 5.0          # s, duration of the homing move
      settle_time: 2.0        # s, hold at home before the pattern starts
      pattern: [hold, sinusoid, hold, sinusoid, hold, ramp, hold]   # per joint: hold | sinusoid | ramp
      amplitude: [0.0, 0.2, 0.0, 0.3, 0.0, 0.0, 0.0]   # rad, sinusoid amplitudes
      period: [10.0, 10.0, 10.0, 8.0, 10.0, 10.0, 10.0]  # s, sinusoid periods
      phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]      # rad, sinusoid phases at the pattern start
      fade_in: 2.0            # s, C4 envelope bringing the sinusoids in from zero amplitude
      ramp_to: [0.0, 0.3, 0.0, 1.7, 0.0, 0.9, 0.0]   # rad, ramp targets (only the ramp joint w1 uses it)
      ramp_duration: [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0]   # s, ramp durations
      limit_margin: 0.02      # rad, the reference stays this far inside the joint limits
      gravity_budget: 40.0    # Nm, max |g(q_d)| on gravity_budget_joint (stretched out needs 53 Nm)
      gravity_budget_joint: left_s1   # the joint whose gravity torque is budgeted
    trigger:
      # contact trigger (section VI.C): the gains of these joints drop to the contact set when the
      # norm of the window-averaged force exceeds force_threshold; restored (ramped) after
      # hold_time below hysteresis * force_threshold
      enabled: true           # false: gains never change on contact
      joints: [left_e1, left_w1]   # joints whose gains drop (the paper's elbow and wrist)
      force_threshold: 8.0    # N
      window: 60              # samples (the paper's 60-sample averaging filter)
      hold_time: 0.5          # s
      hysteresis: 0.8         # restore below 0.8 x force_threshold
      # The contact set per trigger joint (e1, w1); a gain left out keeps its nominal value;
      # validated like the nominal set. The hold's static link stiffness is k = K (K_PM + K_PJ) /
      # (K + K_PM) plus the gravity gradient: nominal 404 / 103 Nm/rad; K_PJ alone cannot go below
      # K K_PM / (K + K_PM) = 162 / 35, so K_PM drops too: k = 19.8 / 6.0 Nm/rad, measured
      # (umvic_bench stiffness) 0.08 / 0.07 of nominal on e1 / w1 and 0.20 at the hand; hold check
      # lambda_min 2.1 Nm/rad (docs/decisions/contact-impedance.md).
      contact:
        K_PM: [10.0, 2.0]     # Nm/rad (nominal 200 / 40)
        # Nms/rad (nominal 15 / 3): the damping drops with the stiffness; with the nominal K_DM the
        # soft hold creeps (slowest mode -1.6 /s, overdamped; a 5 Nm + 1 Nm load still moving 1.5e-3
        # rad/s after 3 s), with 5 / 1.5 it settles in 2.2 s (-2.8 /s; test/test_umvic_tank.py)
        K_DM: [5.0, 1.5]
        K_PJ: [10.0, 4.0]     # Nm/rad (nominal 300 / 80)
      wrench_source: observer # observer: the momentum observer below | topic: the wrench input
    observer:
      # generalised-momentum observer of the external joint torque (control/observer.py), the
      # trigger's force with wrench_source: observer (docs/decisions/momentum-observer.md)
      K_O: 100.0              # rad/s, r' = K_O (tau_e - r): a 15 N hand push trips 8 N in 25 ms (50: 32 ms)
      spring_damping: true    # add D (th' - q') to the measured K (th - q) (needs motor velocity)
      frame: left_hand        # the hand wrench's frame (origin, base axes), as the simulator's wrench
      dls_damping: 0.0001     # lambda^2 of the damped least-squares solution of J^T w = r
    torque_scale: 1.0         # factor on the commanded torque, [0, 1]
    shadow: false             # true: compute and publish signals, send no torque command
    loop:
      # the loop, safety sections: schema and meaning in umvic_ros/params/schema.yaml
      mode: state_triggered   # state_triggered (one step per received state) | timer (own loop at rate_hz)
      rate_hz: 2000.0         # Hz, timer loop rate
      stale_timeout: 0.0      # s, state older than this is stale (safe behaviour); 0 = automatic
                              # (stale_periods x the measured state period)
    motor_state_source: motor_states   # motor_states topic, or spring_torque (th = q + tau_s / K)
