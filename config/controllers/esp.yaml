# ESP tracking control (baseline B; umvic_ros/control/esp.py, registered as "esp"): the stand-in
# for the paper's link-jerk-feedback comparator [20]. FROZEN gains, tuned on free motion only.
#
# Use: these are the defaults of every key of the `esp` section; config/umvic.yaml (or any
# params file) may override any key under `umvic_controller.ros__parameters.esp` with the same
# names (per-joint arrays in that file's `joints` order). Unknown keys are refused.
#
# Tuning rule (per joint i; K, J from config/sea_arm.yaml; m_i = M_ii(home) with home =
# config/umvic.yaml's trajectory.home [0, 0.3, 0, 1.7, 0, 0.3, 0]):
#   K_P = kappa K                                  motor-coordinate stiffness, kappa = 1
#   K_D = 2 zeta_m sqrt((K + K_P) J)               damping ratio of the eta (motor) mode, zeta_m = 0.35
#   D_q = 2 zeta_l sqrt(K_s m_i), K_s = K K_P / (K + K_P)
#                                                  damping ratio of the link error mode, zeta_l = 0.35
# Scan (reference plant test/plant.py with the real D > 0, Baxter limits clamped as the node
# does, sensors of config/worlds/free.yaml: 3.835e-4 rad encoder quantisation on q and th,
# 0.002 rad/s noise on q' and th'; config/umvic.yaml's trajectory from the free world's start
# pose, "slow" as configured and "fast" = periods x 0.4; RMS over 7-14 s, after homing):
#   (kappa, zeta_m, zeta_l)   rms err s1 / e1 slow, fast [rad]      rms dtau/step e1 [Nm]   saturated
#   (1, 0.70, 0.70)           - / -,        2.6e-5 / 8.0e-5          0.67 (fast)             0
#   (1, 0.50, 0.35)           3.0e-5 / 5.8e-5, 2.6e-5 / 6.1e-5       0.27 / 0.28             0
#   (1, 0.35, 0.35) CHOSEN    2.6e-5 / 3.6e-5, 2.3e-5 / 3.9e-5       0.23 / 0.24             0
#   (2, 0.50, 0.35)           3.6e-5 / 3.9e-5, 2.5e-5 / 4.0e-5       0.48 / 0.50             0
#   (1, 0.25, 0.35)           2.6e-5 / 3.3e-5, 2.3e-5 / 3.4e-5       0.20 / 0.21             0
#   (1, 0.35, 0.20)           3.0e-5 / 3.5e-5, 2.4e-5 / 3.1e-5       0.18 / 0.19             0
#   (0.7, 0.35, 0.35)         2.8e-5 / 3.9e-5, 2.3e-5 / 4.3e-5       0.17 / 0.18             0
# With these sensors every setting sits at the quantisation floor (held joints ~1.1e-4 rad RMS,
# the RMS of a uniform 3.835e-4 rad step); the gains mostly trade torque chatter (dominated by
# the D_q q''' and K_D eta' paths of the model-based jerk) against damping. The chosen set keeps
# zeta 0.35 on both modes (initial errors decay within ~1-2 s on the exact model) at a quarter
# of the chatter of the first guess (zeta 0.7). Ideal sensors: RMS errors are 1e-6..1e-5 rad
# for all settings (the D > 0 term the D = 0 design omits). Reproduce one row:
#   .venv/bin/python test/esp_tuning.py --speed slow --seconds 14 --skip 7
#   .venv/bin/python test/esp_tuning.py --speed fast --seconds 14 --skip 7
# Option accel_source: filtered (same gains, same scan): cutoff 200 Hz saturates (rms dtau 26 Nm
# on s1: the 2nd derivative of the 0.002 rad/s velocity noise); 100 / 50 / 20 Hz give s1 / e1
# rms 2.1e-5 / 2.1e-5 (slow) and 1.6e-5 / 1.7e-5..1.9e-5 (fast), no saturation, rms dtau on s1
# 3.3 / 1.0 / 0.32 Nm: 20 Hz is the default cutoff.
joints: [left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2]
esp:
  K_P: [843.0, 843.0, 843.0, 843.0, 250.0, 250.0, 250.0]    # Nm/rad
  K_D: [9.53, 9.53, 9.53, 9.53, 2.21, 2.21, 2.21]           # Nms/rad
  D_q: [16.0, 19.9, 13.3, 11.3, 0.891, 1.29, 0.187]         # Nms/rad (link-side damping)
  ramp_time: 2.0          # s, bring-up: K_P, K_D, D_q ramp (quintic smoothstep) from ramp_from x nominal
  ramp_from: 0.1          # fraction of the nominal gains at reset
  accel_source: model     # model (q'', q''' from the measured state through the model) | filtered
  accel_damping: true     # q'' includes D (th' - q') (the plant's D > 0); false = D = 0 design model
  jerk_damping: false     # true: q''' adds D (th'' - q'') with th'' from the previous command
  filter_cutoff_hz: 20.0  # Hz, Tustin dirty derivatives (accel_source: filtered only); see below
