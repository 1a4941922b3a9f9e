"""Rig / calibration file (``rig.json``): cameras, IMU suit, world frame.

See ``schemas/json/rig.schema.json`` for every field; this module adds the
checks JSON Schema cannot make: rotations are rotations, serials are unique,
the principal point lies in the image.
"""

from __future__ import annotations

import numpy as np

from core.errors import SchemaError
from schemas.json_contract import JsonContract

VERSION = "forcekit.rig/1"


def _rotation_error(r) -> tuple[float, float]:
    r = np.asarray(r, dtype=np.float64)
    return float(np.abs(r.T @ r - np.eye(3)).max()), float(np.linalg.det(r))


def _check_cameras(doc, file, base):
    errors = []
    seen = {}
    for i, cam in enumerate(doc["cameras"]):
        if cam["serial"] in seen:
            first = seen[cam["serial"]]
            errors.append(SchemaError(file, f"cameras[{i}].serial", "serials unique in the rig",
                                      f"'{cam['serial']}' again (as cameras[{first}])"))
        seen.setdefault(cam["serial"], i)
        for pose_key in ("depth_to_color", "world_from_camera"):
            if pose_key in cam:
                err, det = _rotation_error(cam[pose_key]["R"])
                if err > 1e-5 or abs(det - 1.0) > 1e-5:
                    errors.append(SchemaError(file, f"cameras[{i}].{pose_key}.R",
                                              "a rotation matrix (R^T R = I, det R = +1)",
                                              f"|R^T R - I| = {err:.2e}, det {det:.4f}"))
        for sensor in ("color", "depth"):
            k = cam[sensor]
            if not (0 <= k["cx"] <= k["width"] and 0 <= k["cy"] <= k["height"]):
                errors.append(SchemaError(file, f"cameras[{i}].{sensor}.cx",
                                          f"a principal point inside {k['width']}x{k['height']}",
                                          f"({k['cx']}, {k['cy']})"))
    master = doc.get("sync", {}).get("master")
    if master is not None and master not in seen:
        errors.append(SchemaError(file, "sync.master", f"one of the serials {sorted(seen)}",
                                  f"'{master}'"))
    return errors


CONTRACT = JsonContract("rig", VERSION, "rig", checks=[_check_cameras])
