"""Deployment: the policy and its safety layer on the Go2W, in simulation or on the robot.

``interface`` (``LowState``, ``RobotInterface``, damping), ``sim`` (MuJoCo at 1 kHz with the
drivers' motor law), ``unitree`` (the Unitree SDK2 side: channels, message codec and CRC, wire
codec, ``Go2WRobot``, the motion service), ``bridge`` (the
sim-to-sim DDS bridge), ``backends`` (open one by name), ``loop`` (stand-up, policy + safety,
500 Hz command stream, watchdogs), ``commands`` (command files, keyboard), ``sim2sim`` (the check
against the training simulator), ``benchmark`` (loop timing). See docs/deploy.md.
"""
