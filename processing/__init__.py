"""Processing: raw sessions and released data to processed sequences.

Today: :mod:`processing.motion_joints` (the ``body pose`` stage). The FORCE
import, segmentation, tracking, body fitting, IMU fusion, labels, exports and
splits land here (see DESIGN.md)."""
