"""Deployment: the policy and its safety layer on the Go2W, in simulation or on the robot.

``interface`` (``LowState``, ``RobotInterface``, damping, the lying pose), ``sim`` (MuJoCo at
1 kHz with the drivers' motor law, or Unitree's simulator's per-command law), ``unitree`` (the
Unitree SDK2 side: channels, message codec and CRC, wire codec, ``Go2WRobot``, the motion
service), ``profiles`` (what answers on DDS: the Go2W or Unitree's simulator unitree_mujoco),
``bridge`` (the sim-to-sim DDS bridge, and its unitree-mujoco conformance mode), ``backends``
(open one by name), ``loop`` (stand-up, policy + safety, 500 Hz command stream, watchdogs, the
controlled ending), ``commands`` (command files, keyboard), ``sim2sim`` (the check against the
training simulator), ``benchmark`` (loop timing), ``wiretap`` (what travelled on the wire, and
when: rates, damping latency, a run's figures). See docs/deploy.md.
"""
