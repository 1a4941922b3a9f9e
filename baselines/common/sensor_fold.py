"""The object's voxel sensor folded into the first layer of a mixture of experts.

FORCE's and NSM's inputs hold the object's voxel sensor (:func:`features.object_geometry`):
512 cell occupancies, fixed for an object, and the 512 cell centres in the root frame,
``c'_v = A c_v + b`` with ``A`` (3, 3) the object's rotation and ``b`` (3,) its position
in the root frame. That is 2,048 of FORCE's 2,623 inputs, and the first layer's weights
on them are 2,048 x 8 x 512 float32, 34 of its 43 MB: at batch 1 the step reads them
from memory every frame.

Normalised, ``z_vi = (c'_vi - m_vi) / s_vi``, and the centres' share of the first
layer's product ``z W`` is linear in ``A`` and ``b``::

    sum_vi z_vi W_vi = sum_ij A_ij P_ij + sum_i b_i Q_i + C
    P_ij = sum_v c_vj W_vi / s_vi,  Q_i = sum_v W_vi / s_vi,  C = -sum_vi m_vi W_vi / s_vi

and the occupancies' share is a constant that joins ``C``. So per object 13 rows
(``P``, ``Q``, ``C``) replace 2,048. The rollout's inputs are not quite affine: a centre
beyond ``SENSOR_M`` is capped (:func:`features.sensed`) and a normalised value beyond the
input clip is clipped. Those values get a correction, ``(z_k - z'_k) W_k`` for each such
input ``k`` (its true value ``z_k``, its affine value ``z'_k``), so the fold reads one
weight row per corrected value. A row with more than ``MAX_CORRECTED`` of them (an
object far away, every centre capped) takes the full product instead, and so does a
batch larger than ``MAX_BATCH``. The folded product equals the full one up to
floating-point order (float64 here, float32 there; the tests compare).
"""

from __future__ import annotations

import numpy as np
import torch

from baselines.common.features import SENSOR_M, Geometry, Layout, sensed
from baselines.common.moe import ExpertLinear

MAX_CORRECTED = 0.25
"""the share of the centres' inputs beyond which a row takes the full product"""
MAX_BATCH = 4
"""the largest batch the rollout folds: a small batch reads the weights once per step
(memory-bound, where the fold saves time); a large one is compute-bound, and the union
of its rows' corrected inputs spans most of the sensor (120 online trials of the full
release: 1,536 of 1,536, 69 s folded against 65 s unfolded)"""


class SensorFold:
    """The first layer of one network with the sensor folded out.

    layer : the network's first :class:`ExpertLinear` (inputs in ``layout``'s order);
    mean, divisor : (Din,) float32, the input normalisation; clip : the rollout's
    clip of normalised inputs (``z`` beyond it becomes ``clip``).
    """

    def __init__(self, layer: ExpertLinear, layout: Layout, mean: np.ndarray,
                 divisor: np.ndarray, clip: float):
        geo = layout["geometry"]  # the occupancies, then the centres cell by cell
        self.n_cells = (geo.stop - geo.start) // 4
        self.occ = np.arange(geo.start, geo.start + self.n_cells)
        self.centres = np.arange(geo.start + self.n_cells, geo.stop)
        rest = np.ones(layout.size, bool)
        rest[geo] = False
        self.rest = torch.from_numpy(np.flatnonzero(rest))
        self.layer = layer
        with torch.no_grad():
            self.w_rest = layer.stacked[self.rest].contiguous()
        self.m, self.d = mean[self.centres].astype(np.float64), divisor[self.centres].astype(
            np.float64)
        self.mean, self.divisor, self.clip = mean, divisor, clip
        self._objects: dict[str, torch.Tensor] = {}

    @torch.no_grad()
    def rows(self, name: str, geometry: Geometry) -> torch.Tensor:
        """(13, K * hidden) float64, the folded rows of object ``name`` (cached):
        ``P`` (9, A's entries row by row), ``Q`` (3), ``C`` (1)."""
        if name not in self._objects:
            stacked = self.layer.stacked
            w = stacked[torch.from_numpy(self.centres)].double()
            c = torch.from_numpy(np.asarray(geometry.centres, np.float64))  # (V, 3)
            d, m = torch.from_numpy(self.d), torch.from_numpy(self.m)
            wd = (w / d[:, None]).reshape(self.n_cells, 3, -1)  # (V, i, KO)
            p = torch.einsum("vj,vio->ijo", c, wd).reshape(9, -1)
            q = wd.sum(dim=0)
            occ = np.asarray(geometry.occupancy, np.float32)
            z_occ = np.clip((occ - self.mean[self.occ]) / self.divisor[self.occ],
                            -self.clip, self.clip)
            const = -(m / d) @ w + torch.from_numpy(z_occ.astype(np.float64)) @ stacked[
                torch.from_numpy(self.occ)].double()
            self._objects[name] = torch.cat([p, q, const[None]])
        return self._objects[name]

    def corrections(self, rot: np.ndarray, pos: np.ndarray, geometry: list[Geometry]
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Where the rows' sensor inputs leave the affine form: delta (B, 3V) float64,
        the true normalised value minus the affine one (0 where they agree), and
        corrected (B, 3V) bool. rot : (B, 3, 3), pos : (B, 3), the object in the root
        frame; geometry : per row."""
        c = np.stack([g.centres for g in geometry])
        root = np.einsum("nij,nvj->nvi", rot, c) + pos[:, None]
        n = np.linalg.norm(root, axis=-1, keepdims=True)
        capped = np.broadcast_to(n > SENSOR_M, root.shape).reshape(len(root), -1)
        affine = (root.reshape(len(root), -1) - self.m) / self.d
        true = np.clip((sensed(root).reshape(len(root), -1) - self.m) / self.d, -self.clip,
                       self.clip)
        corrected = capped | (np.abs(affine) > self.clip)
        return np.where(corrected, true - affine, 0.0), corrected

    def foldable(self, corrected: np.ndarray) -> np.ndarray:
        """(B,) bool: rows with at most MAX_CORRECTED of their centres' inputs corrected."""
        return corrected.mean(axis=1) <= MAX_CORRECTED

    @torch.no_grad()
    def product(self, xn: torch.Tensor, rot: np.ndarray, pos: np.ndarray,
                objects: list[tuple[str, Geometry]], delta: np.ndarray,
                corrected: np.ndarray) -> torch.Tensor:
        """The first layer's product (B, K * hidden) float32 for normalised inputs xn
        (B, Din); rot (B, 3, 3), pos (B, 3) the objects in the root frames; objects :
        per row, the object's name and sensor (:meth:`rows`); delta, corrected : from
        :meth:`corrections`."""
        coef = torch.from_numpy(np.concatenate(
            [np.asarray(rot, np.float64).reshape(len(rot), 9), np.asarray(pos, np.float64),
             np.ones((len(rot), 1))], axis=1))
        folded = torch.empty(len(rot), self.w_rest.shape[1], dtype=torch.float64)
        names = [n for n, _ in objects]
        for name in dict.fromkeys(names):  # rows of one object share its folded rows
            idx = [k for k, n in enumerate(names) if n == name]
            folded[idx] = coef[idx] @ self.rows(name, objects[idx[0]][1])
        out = xn[:, self.rest] @ self.w_rest + folded.to(xn.dtype)
        cols = np.flatnonzero(corrected.any(axis=0))
        if len(cols):  # one weight row per corrected input (of any row)
            w = self.layer.stacked.index_select(0, torch.from_numpy(self.centres[cols]))
            out += torch.from_numpy(delta[:, cols].astype(np.float32)) @ w
        return out
