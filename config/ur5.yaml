# A Universal Robots UR5 (6 joints) from its public URDF, with the model law: the example
# of "your own arm". Its URDF comes with example-robot-data (pip install 'ilc_ros[arms]').
#   .venv/bin/python scripts/run_experiment.py --config config/ur5.yaml --mode offline
name: ur5
description: >
  A UR5 on its public URDF (example-robot-data), a simulated arm 20 % heavier than the
  model with unmodelled friction, PD gains from one rule, sines on every joint and the
  model law tuned by the design check.

robot:
  urdf: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
  joints: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint,
           wrist_2_joint, wrist_3_joint]
  gravity: [0.0, 0.0, -9.81]
  effort_limit: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]   # N·m, the URDF's limits
  # The gearboxes' reflected rotor inertia, which the URDF leaves out (MuJoCo Menagerie's
  # UR5e states 0.1 kg·m² on every joint); the plant has 20 % more (below).
  armature: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]

trajectory:                # eq. 33's shape on six joints, about a working pose (offset)
  kind: sine
  amplitude: [0.8, 0.5, 0.6, 0.8, 0.8, 1.0]          # rad
  omega: [0.4, 0.6, 0.8, 1.0, 1.2, 1.5]              # rad/s: at most 1.5 rad/s of 3.15
  phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  offset: [0.0, -1.2, 1.2, -1.5, -1.5, 0.0]          # rad: elbow up, wrist down

trial:
  duration: 10.0     # s
  rate: 1000.0       # Hz
  iterations: 10

controller:
  # One rule for every joint: a 6 Hz loop at damping 0.7 on the model's inertia at the
  # offset pose, J = M_jj + armature = [1.875, 3.218, 0.951, 0.341, 0.353, 0.117] kg·m²:
  # kp = J (2π 6)², kd = 2 · 0.7 · J (2π 6).
  kp: [2664.2, 4573.2, 1351.1, 484.9, 502.0, 166.4]
  kd: [98.94, 169.83, 50.18, 18.01, 18.64, 6.18]
  velocity: filtered
  velocity_cutoff: 50.0    # Hz, about eight times the loops' 6 Hz

learning:
  law: model
  gamma: 1.0
  q_cutoff: 10.0
  q_order: 2
  feedforward_limit: [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]
  monitor: rollback
  monitor_tolerance: 0.1

design:                    # sized for this arm: an industrial gearbox's friction
  mass_uncertainty: 0.5
  friction: [6.0, 6.0, 6.0, 3.0, 3.0, 1.5]           # N·m·s/rad, unmodelled viscous, at most
  friction_min: [0.5, 0.5, 0.5, 0.2, 0.2, 0.1]       # and at least
  delay: 0.0
  margin: 0.05

plant:
  # The stated model error: links, inertias and armature 20 % heavier than the model;
  # viscous friction of an industrial gearbox (2-3 N·m·s/rad on the large joints, the
  # three wrist joints alike) and Coulomb friction, neither in the model.
  mass_scale: 1.2
  inertia_scale: 1.2
  armature: [0.12, 0.12, 0.12, 0.12, 0.12, 0.12]
  viscous: [2.5, 3.0, 2.0, 1.0, 1.0, 1.0]
  coulomb: [1.0, 1.5, 1.0, 0.4, 0.4, 0.4]
  coulomb_velocity: 0.02
  integrator: euler
  substeps: 4
  sensor_resolution: 0.0
  sensor_noise: 0.0
seed: 0
