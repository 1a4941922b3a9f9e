"""Tracking a raw session into processed sequences (issue 7, in progress):
per-frame fused foreground clouds (:mod:`~processing.tracking.segment`) and
object tracking against its template (:mod:`~processing.tracking.object_track`).
Body fitting, IMU fusion, labels and the quality record come next."""
