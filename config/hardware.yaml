# A real OpenManipulator-X in current (effort) mode behind ros2_control: a
# joint_state_broadcaster on /joint_states and a JointGroupEffortController on
# /effort_controller/commands, at the bus's 100-200 Hz (docs/design.md, section 2).
#   scripts/run_experiment.py --mode hardware --config config/hardware.yaml --domain-id ID
name: hardware
description: >
  Eq. 33 on the real arm at 200 Hz: the paper's PD, the model law with the gearbox's
  armature, homing between trials and a 0.5 s run-up into eq. 33, tight safety limits.

robot:
  urdf: package://ilc_ros/urdf/open_manipulator_x.urdf
  joints: [joint1, joint2, joint3, joint4]
  gravity: [0.0, 0.0, -9.81]
  # N·m. Well below the 4.1 N·m stall torque: eq. 33 needs < 1 N·m on every joint,
  # and a bound this low keeps a fault from slamming the arm.
  effort_limit: [1.5, 1.5, 1.5, 1.5]
  # kg·m²: the reflected rotor inertia of the XM430-W350's 353.5:1 gearbox (J_rotor
  # times 353.5², 0.004 for a 3.2e-8 kg·m² rotor), which the vendor does not publish.
  # Assumed, not identified: other small geared servos identify at 0.01-0.03, above what
  # design.mass_uncertainty covers here, so identify it on a real arm first. The ID, the
  # model law and the design check (printed at start) use it. With 0 the wrist's
  # 3.8e-4 kg·m² alone leaves Kd = 0.1 at 200 Hz a gain margin of 2.6x (1.1x with one
  # sample of bus delay).
  armature: [0.004, 0.004, 0.004, 0.003]

trajectory:                            # eq. 33, as in the paper
  kind: sine
  amplitude: [2.0943951023931953, 0.7853981633974483, 0.7853981633974483, 1.0471975511965976]
  omega: [0.4, 0.6, 1.5, 1.0]
  phase: [0.0, 0.0, 0.0, 0.0]
  offset: [0.0, 0.0, 0.0, 0.0]

trial:
  duration: 20.0
  rate: 200.0           # Hz: the control grid; /joint_states may come at another rate,
                        # the tables are interpolated to each stamp
  iterations: 10
  reference_rate: 100.0
  run_up: 0.5           # s before eq. 33's t = 0: a homed arm starts at rest and eq. 33 at
                        # up to 1.18 rad/s. Homing goes to q_d(0) - q̇_d(0) * 0.25 s and the
                        # trial's first 0.5 s bring the arm into q_d(0) at speed, learned
                        # with the rest; the RMSE is eq. 33's, after it. Without it the
                        # start's step was most of the error left (docs/benchmarks.md)

controller:
  # The paper's gains. At 200 Hz they stay well inside the discrete stability limit
  # because the XM430's 353.5:1 gearbox reflects its rotor inertia to the joint
  # (milli-kg·m², far above the URDF's wrist 3.8e-4 kg·m²): Kd T / J ~ 0.1.
  kp: [8.0, 8.0, 8.0, 8.0]
  kd: [0.1, 0.1, 0.1, 0.1]
  # The bus reports velocity (0.229 rpm steps): use it rather than differentiating
  # 1.5 mrad encoder steps at 200 Hz.
  velocity: measured
  velocity_cutoff: 20.0

learning:
  law: model            # best on the stand-in arms: offline (README, learning table), and
                        # homed from rest (emulated) 1.74 mrad at trial 5 against the
                        # robust law's 2.28; on the graph 2.0-2.1 (docs/benchmarks.md)
  gamma: 0.8            # below 1: the feedback of a quantised arm is noisier
  q_cutoff: 4.0         # Hz, upper bound (the design check allows 8); with the run-up
                        # 8 Hz gave the same by trial 5 offline, and less margin
  q_order: 2
  feedforward_limit: [1.0, 1.0, 1.0, 1.0]   # N·m: the learned part never dominates
  monitor: rollback
  monitor_tolerance: 0.1
  monitor_patience: 3   # a wall-clock arm sees one-off disturbed trials (a 70 ms stall of
                        # the controller process was measured on a loaded 2-core machine):
                        # undo that trial's update and carry on; freeze after 3 in a row

design:                 # what the law and the check assume about the real arm
  mass_uncertainty: 0.5 # links, payload and armature within x/÷ 1.5 of the model's
  friction: [0.6, 0.6, 0.6, 0.6]        # N·m·s/rad unmodelled viscous friction, at most
  friction_min: [0.1, 0.1, 0.1, 0.1]    # and at least (the gearbox)
  delay: 0.002          # s: USB latency (timer at 1 ms) both ways
  margin: 0.05

safety:
  watchdog_timeout: 0.05    # s: 10 samples at 200 Hz
  hold_kp: [8.0, 8.0, 8.0, 8.0]
  hold_kd: [0.1, 0.1, 0.1, 0.1]

hardware:
  home_time: 3.0            # s, quintic move to the run-up's start (trial.run_up)
  settle_window: 4.0
  settle_time: 0.3
  settle_position: 0.005    # rad, ~3 encoder counts (1.534 mrad each): the trial's initial
                            # state, so it must repeat. A move that ends at rest outside it
                            # adds Kp times its error to the later moves' hold (payload and
                            # gravity the model lacks; 28-43 mrad on the stand-ins), for the
                            # run; the next move then settles
  settle_velocity: 0.05     # rad/s
  start_lead: 1.0           # s from the latest sample to a trial's start: the composed
                            # graph answered ready 150-680 ms after a trial's prepare on the
                            # stand-ins (2 cores, load 1-3), so 0.5 s was often announced
                            # again (that costs twice the lead); the run-up starts from rest

graph:
  ready_timeout: 60.0
seed: 0
