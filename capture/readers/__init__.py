"""Readers of what real rigs record: the raw session's own image sequences
(:mod:`~capture.readers.image_sequence`), Azure Kinect MKV
(:mod:`~capture.readers.azure_mkv`), Xsens MVNX (:mod:`~capture.readers.mvnx`),
BVH (:mod:`~capture.readers.bvh`) and OpenCV camera YAML
(:mod:`~capture.readers.opencv_yaml`). Each returns typed frames with their
device timestamps and raises :class:`core.errors.SchemaError` naming the file,
the key or track, the frame, what was expected and what was found."""
