"""`metareason bench normaliser`: prediction time per normaliser on a 500 x 500 map.

On problems of the two_passages distribution (500 x 500 cells), after a warm-up, one torch
thread: ``predict_ms_*`` per request on a map prepared when it arrived (what metareasoner_node
pays per episode), ``new_map_ms_*`` prepare + predict on a fresh map, ``prepare_ms_*`` the
per-map part alone. Without a trained CNN in the model directory, untrained networks of the same
architecture are timed (the time is the same) and the notes say so.
"""
from __future__ import annotations

import os
import time

import numpy as np

from metareason_ros.core.models import default_model_dir
from metareason_ros.core.normalise.cnn import (DEFAULT_CLEARANCES, CNNConfig, CNNNormaliser,
                                               _net)
from metareason_ros.core.normalise.named import CLASSICAL, CNN_FILE
from metareason_ros.core.world.robot import Robot, same_robot
from metareason_ros.offline.bench.machine import machine_info
from metareason_ros.offline.generation import distributions


def normaliser_bench(models: str | None, repeats: int) -> dict:
    """Every normaliser's timings on ``repeats`` problems; ``models``: the model directory
    (default: the package's). The JSON as a dict."""
    import torch  # torch: ~0.9 s to import, only where a network runs

    torch.set_num_threads(1)
    models = models or default_model_dir()
    problems = [distributions.sample("two_passages", 1000 + i) for i in range(repeats)]
    norms, notes = {n: cls() for n, cls in CLASSICAL.items()}, {}
    stem = os.path.join(models, CNN_FILE)
    if os.path.isfile(stem + ".json") or os.path.isfile(stem + ".pt"):
        # timing only: a CNN of another robot costs the same, so it is timed too
        cnn = norms["cnn"] = CNNNormaliser.load(stem)
        cnn.floor = CLASSICAL["footprint_geodesic"](cnn.robot)  # as load_normaliser("cnn")
        norms["cnn_net"] = CNNNormaliser.load(stem)
        notes["cnn_net"] = "the network alone, without the footprint floor"
        other = ("" if same_robot(cnn.robot, Robot.l_shape())
                 else " for another footprint (timed on the L-shape maps)")
        notes["cnn"] = f"trained ({cnn.config.mode}) from {models}{other}"
    else:
        for mode in ("direct", "hybrid"):
            config = CNNConfig(mode=mode,
                               clearances=DEFAULT_CLEARANCES if mode == "hybrid" else ())
            norms[f"cnn_{mode}"] = CNNNormaliser(_net(128, config.n_scalars), config)
            notes[f"cnn_{mode}"] = "untrained weights (no model file): same architecture"
    result = {"bench": "normaliser", "map_cells": [500, 500], "repeats": repeats,
              "torch_threads": 1, "machine": machine_info(), "notes": notes}
    for name, norm in norms.items():
        CLASSICAL["footprint_geodesic"].forget()  # each normaliser marches its own requests
        p0 = problems[0]
        norm.predict(p0.workspace, p0.start, p0.goal)  # warm-up (and numba's cache load)
        cold, prep, warm = [], [], []
        for p in problems:
            t0 = time.perf_counter()
            norm.prepare(p.workspace)
            t1 = time.perf_counter()
            norm.predict(p.workspace, p.start, p.goal)
            t2 = time.perf_counter()
            norm.predict(p.workspace, p.goal, p.start)  # the map's next request (reversed)
            t3 = time.perf_counter()
            prep.append(1e3 * (t1 - t0))
            cold.append(1e3 * (t2 - t0))
            warm.append(1e3 * (t3 - t2))
        result[name] = {f"{kind}_ms_{q}": round(float(np.percentile(ts, int(q[1:]))), 3)
                        for kind, ts in (("predict", warm), ("new_map", cold), ("prepare", prep))
                        for q in ("p50", "p99")}
    return result
