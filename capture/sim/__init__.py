"""The simulated capture rig: camera models and rig layout
(:mod:`capture.sim.cameras`), ChArUco calibration captures
(:mod:`capture.sim.charuco`), Kinect-like depth, colour and IR rendering
(:mod:`capture.sim.depth`), what a take shows (:mod:`capture.sim.motion`:
replayed sequences; :mod:`capture.sim.procedural`: carry / push / pull driven
by resistance), the Xsens suit (:mod:`capture.sim.xsens`), Azure-Kinect-style
MKV files (:mod:`capture.sim.mkv`) and the raw-session writer with its ground
truth (:mod:`capture.sim.session`, ``forcekit sim``)."""
