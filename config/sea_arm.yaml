# Series-elastic (SEA) parameters of the Baxter-class left arm, one entry per joint.
#
# Together with urdf/baxter_left_arm.urdf this file is the whole robot description of the
# package: the dynamics model (pinocchio), the simulator (MuJoCo) and every controller read
# these two files and nothing restates them. A simulator may perturb them on purpose
# (robustness runs), never the controller.
#
# Model (Spong's reduced model, paper eqs. 1-2):
#   M(q) q'' + C q' + D (q' - th') + K (q - th) + g(q) = tau_e      (link side)
#   J th''   + D (th' - q') + K (th - q)                = tau_m      (motor side)
#
# Provenance (details and sources in ../shared/reference/baxter_left_arm.yaml):
#   K        PUBLISHED (second-hand): Baxter "joint flexure stiffness", 843 Nm/rad shoulder and
#            elbow, 250 Nm/rad wrist (Rethink Hardware Specifications page, as quoted by the
#            paper and used verbatim by a third-party flexible-joint Baxter model).
#   tau_max  PUBLISHED: peak torque = the URDF effort limit, 50 Nm (s0..e1) and 15 Nm (w0..w2).
#            The loader checks it equals the URDF's <limit effort>.
#   J        ESTIMATE: reflected rotor inertia J_rotor * N^2 with guessed gear ratios (no
#            published rotor inertia or gear ratio exists). Motor-side resonance sqrt(K/J)
#            is 13.9 Hz (shoulder/elbow) and 17.8 Hz (wrist).
#   D        ESTIMATE: flexure damping 2 * 0.05 * sqrt(K J) (lightly damped metal flexure).
#
# Units: K [Nm/rad], D [Nms/rad], J [kg m^2], tau_max [Nm].
joint_order: [left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2]
joints:
  left_s0: {K: 843.0, D: 1.0,  J: 0.11, tau_max: 50.0}
  left_s1: {K: 843.0, D: 1.0,  J: 0.11, tau_max: 50.0}
  left_e0: {K: 843.0, D: 1.0,  J: 0.11, tau_max: 50.0}
  left_e1: {K: 843.0, D: 1.0,  J: 0.11, tau_max: 50.0}
  left_w0: {K: 250.0, D: 0.22, J: 0.02, tau_max: 15.0}
  left_w1: {K: 250.0, D: 0.22, J: 0.02, tau_max: 15.0}
  left_w2: {K: 250.0, D: 0.22, J: 0.02, tau_max: 15.0}

# Link-side friction, applied by the simulator only (no controller models it). Default zero so
# that the simulated plant is exactly the model above; robustness runs set it explicitly.
# Estimates for a real Baxter (NOT identified): Coulomb ~1.5 Nm (s0..e1), ~0.45 Nm (w0..w2);
# Rethink's Gazebo description used 0.7 Nms/rad viscous damping on every joint.
# Units: viscous [Nms/rad], coulomb [Nm].
link_friction:
  viscous: {left_s0: 0.0, left_s1: 0.0, left_e0: 0.0, left_e1: 0.0, left_w0: 0.0, left_w1: 0.0, left_w2: 0.0}
  coulomb: {left_s0: 0.0, left_s1: 0.0, left_e0: 0.0, left_e1: 0.0, left_w0: 0.0, left_w1: 0.0, left_w2: 0.0}
