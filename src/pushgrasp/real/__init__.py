"""The real work cell: a UR arm through ur-rtde, a Robotiq 2F-85 through its URCap socket, a RealSense camera
(the ``real`` extra), and fakes of each that speak the same protocols for tests without hardware."""
