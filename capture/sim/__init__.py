"""The simulated capture rig (issue 5, in progress): camera models and rig layout
(:mod:`capture.sim.cameras`), ChArUco calibration captures
(:mod:`capture.sim.charuco`), Kinect-like depth rendering
(:mod:`capture.sim.depth`), the Xsens suit (:mod:`capture.sim.xsens`) and the
raw-session writer (:mod:`capture.sim.session`, ``forcekit sim``). Procedural
motion and MKV files come next."""
