"""Capture: rig description, ChArUco calibration, Kinect-Xsens sync, sensor
readers and recorders, and ``capture.sim``, the simulated rig with ground truth.

(Filled by the capture and simulated-rig issues; the raw-session contract it
writes is :mod:`schemas.raw_session`.)"""
