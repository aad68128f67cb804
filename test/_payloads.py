"""Model files that carry a pickle payload, for the tests that check no loader runs one.

Unpickling a :class:`Payload` calls ``os.mkdir(marker)``: a loader that ran the pickle would
leave that directory behind, so "nothing ran" is a directory that does not exist.
"""
import hashlib
import json
import os

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED_CNN_MANIFEST = os.path.join(ROOT, "models", "normaliser", "cnn.json")


class Payload:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def policy_npz(path, marker, method: str = "dos", planner: str = "RRTstar") -> str:
    """A policy file whose manifest is complete and lists an object array holding a payload."""
    from metareason_ros.core.modelfiles import FORMAT, FORMAT_VERSION, MANIFEST_KEY

    ws = np.array([0.8])
    man = {"format": FORMAT, "format_version": FORMAT_VERSION, "method": method,
           "features": [], "w": [0.8], "planner": planner, "data": {}, "seed": 0,
           "validation": {}, "params": {},
           "arrays": {"ws": {"dtype": ws.dtype.str, "shape": [1]},
                      "values": {"dtype": "|O", "shape": [1]}},
           "arrays_sha256": "0" * 64}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "wb") as f:  # np.savez pickles object arrays (allow_pickle on save)
        np.savez(f, **{MANIFEST_KEY: np.array(json.dumps(man)), "ws": ws,
                       "values": np.array([Payload(marker)], dtype=object)})
    return str(path)


def cnn_files(model_dir, marker) -> str:
    """model_dir/normaliser/cnn.pt: a torch file whose pickle holds a payload, beside the
    shipped manifest with weights_sha256 set to this file's hash (so only the loader's refusal
    to unpickle stands between the file and the payload)."""
    import torch

    d = os.path.join(str(model_dir), "normaliser")
    os.makedirs(d, exist_ok=True)
    pt = os.path.join(d, "cnn.pt")
    torch.save({"conv1.weight": Payload(marker)}, pt)
    with open(pt, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    with open(SHIPPED_CNN_MANIFEST, encoding="utf-8") as f:
        man = json.load(f)
    man["weights_sha256"] = digest
    with open(os.path.join(d, "cnn.json"), "w", encoding="utf-8") as f:
        json.dump(man, f)
    return pt
