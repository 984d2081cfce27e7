# The paper's experiment: "Learning Feedforward Control for Industrial Manipulators".
# OpenManipulator-X, eq. 33 sines, Kp = 8 I, Kd = 0.1 I, law eq. 8 with gamma = 0.3,
# 20 s trials at 1 kHz, trials 0..10 (Table 2's "after 10 iterations" is trial 10).
name: paper
description: >
  Paper reproduction: ID + PD + eq. 8 on a simulated OpenManipulator-X whose true
  dynamics differ from the URDF the inverse dynamics uses (see plant below).

robot:
  urdf: package://ilc_ros/urdf/open_manipulator_x.urdf
  joints: [joint1, joint2, joint3, joint4]
  gravity: [0.0, 0.0, -9.81]
  effort_limit: [4.1, 4.1, 4.1, 4.1]   # N·m, XM430-W350 stall torque at 12 V

trajectory:                            # eq. 33
  kind: sine
  amplitude: [2.0943951023931953, 0.7853981633974483, 0.7853981633974483, 1.0471975511965976]
  omega: [0.4, 0.6, 1.5, 1.0]          # rad/s
  phase: [0.0, 0.0, 0.0, 0.0]
  offset: [0.0, 0.0, 0.0, 0.0]

trial:
  duration: 20.0     # s; the paper does not say; 20 s covers a period of joint1 (15.7 s)
  rate: 1000.0       # Hz
  iterations: 10

controller:
  kp: [8.0, 8.0, 8.0, 8.0]
  kd: [0.1, 0.1, 0.1, 0.1]
  velocity: filtered       # the paper low-pass filters the position derivative
  velocity_cutoff: 50.0    # Hz; not stated in the paper. About twice the stiffest PD
                           # loop's natural frequency (wrist: sqrt(8/3.8e-4) = 23 Hz)

learning:
  law: paper
  gamma: 0.3
  feedforward_limit: [4.1, 4.1, 4.1, 4.1]
  monitor: none            # report growth only: the paper's law runs as written

plant:
  # Model mismatch. The paper states none, but without one ID + PD tracks almost
  # perfectly and Table 2's "before" column cannot happen. Calibrated against that
  # column only (trial-0 RMSE 0.0146 / 0.0216 / 0.0260 / 0.0198 rad against the
  # paper's 0.0145 / 0.0217 / 0.0262 / 0.0191), never against the learning result:
  #  * links 20 % heavier than the URDF, inertias likewise (the real arm is ~0.1 kg
  #    heavier than its URDF: the e-Manual gives 0.70 kg);
  #  * unmodelled joint friction: viscous in N·m·s/rad, larger on joint2, which
  #    carries the arm's weight through its gear, and Coulomb 0.05 N·m, inside the
  #    0.015-0.11 N·m identified on a real arm (a third-party study).
  mass_scale: 1.2
  inertia_scale: 1.2
  viscous: [0.12, 0.28, 0.185, 0.15]
  coulomb: [0.05, 0.05, 0.05, 0.05]
  coulomb_velocity: 0.02   # rad/s, tanh smoothing of sign(v)
  integrator: euler        # semi-implicit; 4 substeps per 1 ms sample. Halving the
  substeps: 4              # step changes trial-0 RMSE by < 0.01 % (test_plant_accuracy)
  sensor_resolution: 0.0   # ideal sensor, as a Simulink model; the XM430's 1.5339808e-3
  sensor_noise: 0.0        # rad/count: --set plant.sensor_resolution=1.5339808e-3
seed: 0
