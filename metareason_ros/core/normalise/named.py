"""Normalisers by name: the classical ones of ``normalisers`` and the CNN from a model directory.

Kept apart from both so that the CNN module can build on the classical normalisers without either
importing the other.
"""
from __future__ import annotations

import os

from metareason_ros.core.world.robot import Robot
from metareason_ros.core.normalise.normalisers import (FootprintGeodesic, Geodesic, Normaliser,
                                                       StraightLine)
from metareason_ros.core.normalise.cnn import CNNNormaliser
from metareason_ros.core.world.robot import same_robot

CLASSICAL = {"straight_line": StraightLine, "geodesic": Geodesic,
             "footprint_geodesic": FootprintGeodesic}
# classical normalisers that predict for a given robot (the others ignore it)
_OF_ROBOT = {"geodesic", "footprint_geodesic"}
LEARNED = ("cnn", "cnn_net")  # cnn_net: the network alone, without the footprint floor
CNN_FILE = "normaliser/cnn"  # models/normaliser/cnn.pt + cnn.json


def names() -> list[str]:
    """Normaliser names ``load_normaliser`` accepts."""
    return sorted(CLASSICAL) + list(LEARNED)


class NormaliserRobotError(ValueError):
    """A learned normaliser trained for another robot footprint than the one asked for."""


def load_normaliser(name: str, model_dir: str | None = None,
                    robot: Robot | None = None) -> Normaliser:
    """A normaliser by name: a classical one, or the CNN from ``model_dir/normaliser/cnn.pt``.

    ``robot`` (default: the L shape) is whose optimum is predicted: the geodesic's disc is its
    inscribed circle; a CNN must have been trained for the same footprint, and its prediction
    never goes below the footprint geodesic of that robot (``CNNNormaliser.floor``).
    Raises ValueError naming the choices for an unknown name, FileNotFoundError when the CNN's
    files are not in ``model_dir``, NormaliserFileError (a ValueError naming the file) when
    they are broken or of another format version, and NormaliserRobotError when the CNN
    learned another robot's optima.
    """
    robot = robot or Robot.l_shape()
    if name in _OF_ROBOT:
        return CLASSICAL[name](robot)
    if name in CLASSICAL:
        return CLASSICAL[name]()
    if name not in LEARNED:
        raise ValueError(f"normaliser: unknown name {name!r}; choose one of {', '.join(names())}")
    if not model_dir:
        raise ValueError(f"normaliser {name!r}: give the model directory that holds "
                         f"{CNN_FILE}.pt and {CNN_FILE}.json")
    stem = os.path.join(model_dir, CNN_FILE)
    if not (os.path.isfile(stem + ".json") or os.path.isfile(stem + ".pt")):
        raise FileNotFoundError(f"normaliser {name!r}: no {stem}.json / .pt (train one with "
                                "`metareason train --method cnn`)")

    cnn = check_robot(CNNNormaliser.load(stem), robot, stem)
    if name == "cnn":
        cnn.floor = FootprintGeodesic(cnn.robot)
    return cnn


def check_robot(cnn, robot: Robot | None, stem: str):
    """``cnn`` if it learned ``robot``'s optima (default the L shape), else NormaliserRobotError."""
    robot = robot or Robot.l_shape()
    if not same_robot(cnn.robot, robot):
        raise NormaliserRobotError(
            f"normaliser 'cnn' in {stem}.json learned the optima of the footprint "
            f"{cnn.robot.flat()}, not of this robot's {robot.flat()}: train a CNN on datasets "
            "of this robot (`metareason train --method cnn`) or use the geodesic normaliser")
    return cnn
