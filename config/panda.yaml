# A Franka Emika Panda (7 joints; its fingers locked) from its public URDF, with the model
# law. Its URDF comes with example-robot-data (pip install 'ilc_ros[arms]').
#   .venv/bin/python scripts/run_experiment.py --config config/panda.yaml --mode offline
name: panda
description: >
  A Panda on its public URDF (example-robot-data), a simulated arm 20 % heavier than the
  model with unmodelled friction, PD gains from one rule, sines on every joint about its
  ready pose and the model law tuned by the design check.

robot:
  urdf: package://example-robot-data/robots/panda_description/urdf/panda.urdf
  joints: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5,
           panda_joint6, panda_joint7]
  gravity: [0.0, 0.0, -9.81]
  effort_limit: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]   # N·m, the URDF's limits
  # The gearboxes' reflected rotor inertia, which the URDF leaves out: assumed 0.1 kg·m²
  # on every joint, as config/ur5.yaml; the plant has 20 % more (below).
  armature: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]

trajectory:                # eq. 33's shape on seven joints, about the ready pose (offset)
  kind: sine
  amplitude: [0.8, 0.4, 0.6, 0.5, 0.8, 0.5, 0.8]     # rad, inside every joint's limits
  omega: [0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6]         # rad/s: at most 1.28 rad/s of 2.175
  phase: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  offset: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]

trial:
  duration: 10.0     # s
  rate: 1000.0       # Hz
  iterations: 10

controller:
  # One rule for every joint: a 6 Hz loop at damping 0.7 on the model's inertia at the
  # ready pose, J = M_jj + armature = [0.630, 1.654, 1.085, 1.056, 0.143, 0.154, 0.107]
  # kg·m²: kp = J (2π 6)², kd = 2 · 0.7 · J (2π 6).
  kp: [895.7, 2350.5, 1541.5, 1501.0, 203.8, 219.2, 151.6]
  kd: [33.26, 87.29, 57.25, 55.74, 7.57, 8.14, 5.63]
  velocity: filtered
  velocity_cutoff: 50.0    # Hz, about eight times the loops' 6 Hz

learning:
  law: model
  gamma: 1.0
  q_cutoff: 10.0
  q_order: 2
  feedforward_limit: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
  monitor: rollback
  monitor_tolerance: 0.1

design:                    # sized for this arm: an industrial gearbox's friction
  mass_uncertainty: 0.5
  friction: [4.0, 4.0, 4.0, 4.0, 1.5, 1.5, 1.5]      # N·m·s/rad, unmodelled viscous, at most
  friction_min: [0.3, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1]  # and at least
  delay: 0.0
  margin: 0.05

plant:
  # The stated model error: links, inertias and armature 20 % heavier than the model;
  # viscous and Coulomb friction of its gearboxes (the four large joints alike, the three
  # small ones alike), neither in the model.
  mass_scale: 1.2
  inertia_scale: 1.2
  armature: [0.12, 0.12, 0.12, 0.12, 0.12, 0.12, 0.12]
  viscous: [1.5, 1.5, 1.5, 1.5, 0.5, 0.5, 0.5]
  coulomb: [0.8, 0.8, 0.8, 0.8, 0.3, 0.3, 0.3]
  coulomb_velocity: 0.02
  integrator: euler
  substeps: 4
  sensor_resolution: 0.0
  sensor_noise: 0.0
seed: 0
