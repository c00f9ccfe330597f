# SEA parameters of the test arm urdf sea3_arm.urdf (made up, Baxter-like orders of magnitude).
# Units: K [Nm/rad], D [Nms/rad], J [kg m^2], tau_max [Nm] (= the URDF effort limits).
joint_order: [a1, a2, a3]
joints:
  a1: {K: 600.0, D: 0.7, J: 0.08, tau_max: 40.0}
  a2: {K: 600.0, D: 0.7, J: 0.08, tau_max: 40.0}
  a3: {K: 200.0, D: 0.17, J: 0.015, tau_max: 12.0}
