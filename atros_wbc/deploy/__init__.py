"""Deployment: the policy and its safety layer on the Go2W, in simulation or on the robot.

``interface`` (``LowState``, ``RobotInterface``, damping), ``sim`` (MuJoCo at 1 kHz with the
drivers' motor law), ``unitree`` (Unitree SDK2 DDS codec and ``Go2WRobot``), ``bridge`` (the
sim-to-sim DDS bridge), ``backends`` (open one by name), ``loop`` (stand-up, policy + safety,
500 Hz command stream, watchdogs), ``commands`` (command files, keyboard), ``sim2sim`` (the check
against the training simulator), ``benchmark`` (loop timing). See docs/deploy.md.
"""
