"""The simulated capture rig (issue 5, in progress): camera models and rig layout
(:mod:`capture.sim.cameras`), ChArUco calibration captures
(:mod:`capture.sim.charuco`) and Kinect-like depth rendering
(:mod:`capture.sim.depth`). Motion, the Xsens suit, MKV / image writers and
``forcekit sim`` come next."""
