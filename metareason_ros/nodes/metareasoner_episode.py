"""What metareasoner_node knows of one episode: its context, its policy, where its decisions are.

Filled from the planner's ``metareason/episode`` events (request, start) and updated per
profile step; the node holds the current one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class Episode:
    id: int
    info: dict
    predicted: float = math.nan
    normaliser_note: str = ""
    first_cost: float = math.nan
    steps: int = 0
    ready: bool = False  # reset with the first cost: decisions can be made
    last_step: int = -1
    stopped: bool = False
    stop_step: int | None = None
    pending: list = field(default_factory=list)  # samples that came before the first cost
    policy: object = None
    policy_name: str = ""
    policy_loaded: object = None
    w: float = 0.8
    levels: int = 30
