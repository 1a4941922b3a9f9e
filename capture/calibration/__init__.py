"""Rig calibration: boards and their detection (:mod:`~capture.calibration.board`),
intrinsics (:mod:`~capture.calibration.intrinsics`), extrinsics from simultaneous
board views with a pose graph and bundle adjustment
(:mod:`~capture.calibration.extrinsics`), the gravity-aligned world frame from the
floor and the accelerometers (:mod:`~capture.calibration.floor`), the picture of
the rig (:mod:`~capture.calibration.plot`) and the stage that ties them together
(:mod:`~capture.calibration.stage`, ``forcekit calibrate``)."""
