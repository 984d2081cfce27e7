# A stock OpenManipulator-X (ROBOTIS' Jazzy stack): ros2_control at update_rate 100,
# joint_state_broadcaster on /joint_states, and the JointTrajectoryController
# arm_controller with a position command interface only (Operating Mode 3, position PID
# 800/100/100). ilc_ros sends each trial as one JointTrajectory and learns a reference
# correction between trials; no Python in the servo loop.
#   scripts/run_experiment.py --mode hardware --config config/hardware_trajectory.yaml --domain-id ID
name: hardware_trajectory
description: >
  Eq. 33 through the stock arm_controller: reference-update ILC (q_ref = q_d + dq) with L
  and the phase lead from a servo model fitted to trial 0, homing to q_ref(0).

robot:
  urdf: package://ilc_ros/urdf/open_manipulator_x.urdf
  joints: [joint1, joint2, joint3, joint4]
  gravity: [0.0, 0.0, -9.81]

trajectory:                            # eq. 33, as in the paper
  kind: sine
  amplitude: [2.0943951023931953, 0.7853981633974483, 0.7853981633974483, 1.0471975511965976]
  omega: [0.4, 0.6, 1.5, 1.0]
  phase: [0.0, 0.0, 0.0, 0.0]
  offset: [0.0, 0.0, 0.0, 0.0]

trial:
  duration: 20.0
  rate: 100.0           # Hz: the grid the error is learned on = the bus (update_rate 100);
                        # /joint_states come at their own stamps and are interpolated onto it
  iterations: 10
  reference_rate: 100.0 # Hz: trajectory points; the JTC splines between them (quintic, as
                        # they carry positions, velocities and accelerations)

learning:
  gamma: 0.9            # L as a fraction of the identified servo's inverse DC gain: below 1
                        # leaves room for the model's error (a first-order fit of a PID loop)
  q_cutoff: 4.0         # Hz, zero phase: eq. 33 and its harmonics sit below 1 Hz; the stiff
  q_order: 2            # servos (~5 Hz) and the 100 Hz bus quantise above it; 3 Hz regrew
                        # in the prototype, it cut the lead's correction too close
  reference_design: identify
  reference_lead: 0.03  # s: used with reference_design fixed (3 bus periods: the JTC's
                        # one-period look-ahead, the XM430 profile and the servo's lag)
  reference_limit: [0.3, 0.3, 0.3, 0.3]  # rad: a correction never reshapes the motion; a
                        # soft servo without integral action (PD 12/0.3 N·m/rad, 150 g) trails
                        # by up to 0.18 rad in trial 0 and needed more than 0.15 (stuck at
                        # 4.9 mrad on joint3 with 0.15; 0.84 mrad with 0.3)
  monitor: rollback
  monitor_tolerance: 0.2   # relative growth; quantisation (1.5 mrad) makes small RMSEs noisy
  monitor_patience: 3

safety:
  watchdog_timeout: 2.0     # s: /joint_states silent this long sends the hold trajectory
                            # and aborts the trial. The servo loop runs in the controller
                            # manager whatever ilc_ros does, and the JTC keeps playing the
                            # planned motion, so this watches for a dead stream, not the
                            # loop's timing; every sample is still checked against the
                            # envelope when it comes. A Python stand-in arm on this loaded
                            # 2-core machine (load 15-18) went silent for 0.5-1.1 s
  max_tracking_error: [0.35, 0.35, 0.35, 0.35]  # rad: twice the 0.18 rad peak of that soft
                        # servo in trial 0 (a stiff one peaks at 0.03-0.04 rad)
  limit_margin: 0.01

hardware:
  interface: trajectory
  trajectory_topic: /arm_controller/joint_trajectory
  command_interfaces: [position]   # the vendor xacro: position only
  home_time: 3.0            # s, quintic move to q_ref(0)
  settle_window: 4.0
  settle_time: 0.5          # s at rest: the trial's initial state is what repeats
  settle_position: 0.1      # rad: loose on purpose. A servo without gravity compensation
                            # sags g/kp (0.04-0.06 rad for a soft one without integral: it
                            # never came within 0.03, and homing failed); the sag repeats,
                            # and dq(0) takes it out of the next homing target
  settle_velocity: 0.03     # rad/s: about one velocity count of the XM430 (0.024 rad/s)
  start_lead: 0.5           # s: header.stamp this far ahead of now (the trial's message
                            # is built beforehand; 0.2 s was too little for a process
                            # lagging ~1 s behind its samples on a loaded machine)
  run_up: 1.0               # s: from rest into q_ref(0) at eq. 33's starting speed
  stop_time: 1.0            # s: the trial ends at rest (the JTC rejects a moving last point)

graph:
  ready_timeout: 60.0
seed: 0
