"""Body model: posing throughput in numpy and torch, backward pass, stand-in build."""

import os
import tempfile
import time

import numpy as np
import torch

from tests.perf.timing import best_of

BATCH = 256


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from core.body.standin import build_standin_arrays, load_standin

    t = time.perf_counter()
    build_standin_arrays()
    build_s = time.perf_counter() - t
    model = load_standin()
    rng = np.random.default_rng(0)
    pose = rng.normal(scale=0.3, size=(BATCH, 156))
    trans = rng.normal(size=(BATCH, 3))
    np_s = best_of(lambda: model.forward(pose, trans=trans))
    tp = torch.tensor(pose, dtype=torch.float32)
    tt = torch.tensor(trans, dtype=torch.float32)
    with torch.no_grad():
        t_s = best_of(lambda: model.forward(tp, trans=tt))
    tp.requires_grad_(True)

    def fwd_bwd():
        out = model.forward(tp, trans=tt)
        out.vertices.square().sum().backward()

    fb_s = best_of(fwd_bwd, 3)
    com_out = model.forward(pose, trans=trans)
    com_s = best_of(lambda: model.center_of_mass(com_out))
    return [
        {"figure": "stand-in build (marching cubes + decimation + weights)",
         "value": round(build_s, 2), "unit": "s"},
        {"figure": f"pose stand-in, numpy float64, batch {BATCH}",
         "value": round(BATCH / np_s), "unit": "frames/s"},
        {"figure": f"pose stand-in, torch float32 CPU, batch {BATCH}",
         "value": round(BATCH / t_s), "unit": "frames/s"},
        {"figure": f"pose + backward, torch float32 CPU, batch {BATCH}",
         "value": round(BATCH / fb_s), "unit": "frames/s"},
        {"figure": "whole-body centre of mass, numpy",
         "value": round(BATCH / com_s), "unit": "frames/s"},
        {"figure": "torch threads", "value": torch.get_num_threads(), "unit": "threads"},
    ]
