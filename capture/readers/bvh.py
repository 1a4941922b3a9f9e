"""BVH motion (any rotation order per joint, any units).

Channels are applied as BVH defines them: a joint's local transform is its
``OFFSET`` (plus position channels, when it has them) and the rotation
channels multiplied in the order they are listed (``Zrotation Xrotation
Yrotation`` -> ``R = Rz Rx Ry``, intrinsic, degrees). Units are those of the
file; ``units="auto"`` infers them from the rest skeleton's size (a person
is 1 to 2.5 m tall: metres below 3, inches below 100, centimetres below 300,
millimetres above), and :meth:`BvhMotion.positions` returns metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from capture.readers.registry import Reader, register
from core.errors import ConfigError, SchemaError

UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
_AXES = {"X": 0, "Y": 1, "Z": 2}


@dataclass
class BvhMotion:
    """A parsed BVH file.

    names : joint names (End Sites excluded); parents : (J,) parent index, -1 for roots
    offsets : (J, 3) file units; channels : per joint the channel names
    motion : (T, C) channel values (file units, degrees); frame_time : seconds
    units : the unit of the file's lengths (``m``, ``cm``, ``mm``, ``inch``)
    """

    path: Path
    names: list[str]
    parents: np.ndarray
    offsets: np.ndarray
    channels: list[list[str]]
    motion: np.ndarray
    frame_time: float
    units: str
    units_inferred: bool

    @property
    def frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time if self.frame_time > 0 else 0.0

    def rotation_orders(self) -> list[str]:
        """Per joint the rotation channel order, e.g. ``ZXY``."""
        return ["".join(c[0] for c in ch if c.endswith("rotation")) for ch in self.channels]

    def local_transforms(self) -> np.ndarray:
        """(T, J, 4, 4) local transforms in metres."""
        t, j = self.frames, len(self.names)
        scale = UNITS_M[self.units]
        out = np.tile(np.eye(4), (t, j, 1, 1))
        col = 0
        for k, chans in enumerate(self.channels):
            pos = np.broadcast_to(self.offsets[k] * scale, (t, 3)).copy()
            rot = np.tile(np.eye(3), (t, 1, 1))
            for name in chans:
                v = self.motion[:, col]
                col += 1
                axis = _AXES[name[0].upper()]
                if name.lower().endswith("position"):
                    pos[:, axis] += v * scale
                else:
                    rot = rot @ _axis_rotation(axis, np.radians(v))
            out[:, k, :3, :3], out[:, k, :3, 3] = rot, pos
        return out

    def positions(self) -> np.ndarray:
        """(T, J, 3) joint positions, metres, in the file's frame."""
        local = self.local_transforms()
        world = np.empty_like(local)
        for k, p in enumerate(self.parents):
            world[:, k] = local[:, k] if p < 0 else world[:, p] @ local[:, k]
        return world[..., :3, 3]

    def summary(self) -> dict:
        return {"format": "bvh", "path": str(self.path), "joints": len(self.names),
                "joint_names": self.names, "frames": self.frames,
                "frame_time_s": self.frame_time, "fps": round(self.fps, 6),
                "units": self.units, "units_inferred": self.units_inferred,
                "rotation_orders": sorted(set(self.rotation_orders()) - {""})}


def _axis_rotation(axis: int, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    m = np.tile(np.eye(3), (a.size, 1, 1))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[:, i, i], m[:, i, j], m[:, j, i], m[:, j, j] = c, -s, s, c
    return m


def infer_units(offsets: np.ndarray, parents: np.ndarray) -> str:
    """Unit of a human skeleton's offsets from its rest-pose size."""
    pos = np.zeros_like(offsets)
    for k, p in enumerate(parents):
        pos[k] = offsets[k] if p < 0 else pos[p] + offsets[k]
    size = float(np.ptp(pos, axis=0).max()) if len(pos) else 0.0
    return "m" if size < 3 else "inch" if size < 100 else "cm" if size < 300 else "mm"


def read_bvh(path: str | Path, units: str = "auto") -> BvhMotion:
    """Parse a BVH file; ``units``: ``auto`` or one of :data:`UNITS_M`."""
    path = Path(path)
    if units != "auto" and units not in UNITS_M:
        raise ConfigError(f"BVH units must be auto or one of {sorted(UNITS_M)}, got {units!r}")
    try:
        text = path.read_text()
    except OSError as exc:
        raise SchemaError(path, None, "a BVH file", f"unreadable ({exc})") from exc
    tokens = text.split()
    pos = 0

    def take(expected: str | None = None) -> str:
        nonlocal pos
        if pos >= len(tokens):
            raise SchemaError(path, expected or "token", expected or "more text",
                              "the end of the file")
        tok = tokens[pos]
        pos += 1
        if expected is not None and tok.upper() != expected.upper():
            raise SchemaError(path, expected, expected, repr(tok))
        return tok

    take("HIERARCHY")
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []
    while True:
        tok = take()
        up = tok.upper()
        if up in ("ROOT", "JOINT"):
            name = take()
            take("{")
            take("OFFSET")
            off = [float(take()) for _ in range(3)]
            take("CHANNELS")
            n = int(take())
            chans = [take() for _ in range(n)]
            for c in chans:
                if c[0].upper() not in _AXES or not c.lower().endswith(("position", "rotation")):
                    raise SchemaError(path, f"CHANNELS of {name}", "Xposition ... Zrotation",
                                      repr(c))
            names.append(name)
            parents.append(stack[-1] if stack else -1)
            offsets.append(off)
            channels.append(chans)
            stack.append(len(names) - 1)
        elif up == "END":
            take()  # Site
            take("{")
            take("OFFSET")
            for _ in range(3):
                take()
            take("}")
        elif tok == "}":
            if not stack:
                raise SchemaError(path, "}", "a matching {", "an extra }")
            stack.pop()
        elif up == "MOTION":
            break
        else:
            raise SchemaError(path, "HIERARCHY", "ROOT, JOINT, End Site, } or MOTION",
                              repr(tok))
    if stack:
        raise SchemaError(path, "HIERARCHY", "balanced braces", f"{len(stack)} left open")
    take("Frames:")
    frames = int(take())
    take("Frame")
    take("Time:")
    frame_time = float(take())
    width = sum(len(c) for c in channels)
    values = tokens[pos:]
    if len(values) != frames * width:
        got = len(values) / width if width else 0
        raise SchemaError(path, "MOTION", f"{frames} frames x {width} channels "
                          f"({frames * width} values)", f"{len(values)} values "
                          f"({got:.2f} frames)", frame=int(got) if got < frames else None)
    motion = np.array(values, dtype=np.float64).reshape(frames, width)
    offsets = np.array(offsets, np.float64).reshape(-1, 3)
    parents = np.array(parents, np.int64)
    inferred = units == "auto"
    return BvhMotion(path, names, parents, offsets, channels, motion, frame_time,
                     infer_units(offsets, parents) if inferred else units, inferred)


class BvhReader(Reader):
    name = "bvh"
    description = "Biovision hierarchy motion (skeleton offsets and channels per frame)"
    suffixes = (".bvh",)
    stream_kind = "bvh"

    def open(self, path: Path) -> BvhMotion:
        return read_bvh(path)


register(BvhReader())
