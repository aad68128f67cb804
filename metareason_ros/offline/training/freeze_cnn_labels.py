"""Freeze the labels the shipped CNN was trained and scored on (test/data/cnn_held_out_labels.json).

    .venv/bin/python scripts/freeze_cnn_labels.py [MODELS_DIR]

Run after `metareason reproduce --models-out models` retrains the CNN: for every distribution of
the CNN's training data, the held-out problems (datasets.is_held_out) with the label the CNN
learned (best_known_optimum: the lattice optimum, the reference runs and every run's final
cost). test_shipped_models.py checks the shipped CNN's stated held-out accuracy against them, so
a later relabelling of the datasets does not silently change what that test measures.
"""
import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> None:
    from metareason_ros.offline.generation.datasets import is_held_out, load_dataset

    models = sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "models")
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
