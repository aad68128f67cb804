"""Freeze the labels the shipped CNN was trained and scored on (test/data/cnn_held_out_labels.json).

    .venv/bin/python -m metareason_ros.offline.training.freeze_cnn_labels [MODELS_DIR]

Run after `metareason reproduce --models-out models` retrains the CNN: for every distribution of
the CNN's training data, the held-out problems (datasets.is_held_out) with the label the CNN
learned (best_known_optimum: the lattice optimum, the reference runs and every run's final
cost). test_shipped_models.py checks the shipped CNN's stated held-out accuracy against them, so
a later relabelling of the datasets does not silently change what that test measures.
"""
import argparse
import json
import os

from metareason_ros.offline.generation.datasets import is_held_out, load_dataset

# the repository root (models/, the datasets, test/data/): three folders above this file
ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("models", nargs="?", default=os.path.join(ROOT, "models"),
                    help="the models folder whose normaliser/cnn.json names the CNN's data "
                         "(default: the repository's models/)")
    models = ap.parse_args(argv).models
    with open(os.path.join(models, "normaliser", "cnn.json"), encoding="utf-8") as f:
        manifest = json.load(f)
    out = {}
    for d in manifest["training_data"]:
        ds = load_dataset(os.path.join(ROOT, d["dir"]))
        out[d["env"]] = [[wid, float(w["best_known_optimum"])]
                         for wid, w in sorted(ds.workspaces.items())
                         if is_held_out(ds.workspace(wid), w["start"], w["goal"])]
    doc = {"source": "held-out problems (datasets.is_held_out) of the committed datasets with "
                     "the labels (best_known_optimum) the shipped CNN was trained and scored on "
                     f"(its manifest: {manifest['command']}, weights {manifest['weights_sha256'][:12]})",
           "distributions": out}
    path = os.path.join(ROOT, "test", "data", "cnn_held_out_labels.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump(doc, f)
    print(f"{path}: {sum(len(v) for v in out.values())} problems")


if __name__ == "__main__":
    main()
