# ESP tracking control (baseline B, umvic_ros/control/esp.py): frozen gains (PROVISIONAL, being tuned).
joints: [left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2]
esp:
  K_P: [843.0, 843.0, 843.0, 843.0, 250.0, 250.0, 250.0]
  K_D: [19.0, 19.0, 19.0, 19.0, 4.4, 4.4, 4.4]
  D_q: [44.0, 44.0, 22.0, 22.0, 2.0, 2.0, 0.4]
  ramp_time: 2.0
  ramp_from: 0.1
  accel_source: model
  accel_damping: true
  jerk_damping: false
  filter_cutoff_hz: 200.0
