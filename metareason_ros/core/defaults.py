"""The defaults of every user-facing setting, defined once for the nodes, the CLI and the core.

planner_node's and metareasoner_node's parameters, `metareason plan` / `demo` / `bench` options,
RunConfig and the episode state read them from here, so one request means the same everywhere.
config/metareason.yaml repeats them for users (test/test_layout.py checks that it agrees).
"""
PLANNER = "RRTstar"  # OMPL anytime planner
RUNNING_TIME = 1.0  # s of phase 2 after the first solution: the shipped models' budget
STEPS = 200  # decision steps T; a profile has T + 1 samples
PHASE1_TIME = 5.0  # s allowed to find a first solution
W = 0.8  # U = w q - (1 - w) t
CLOCK = "wall"  # live planning: the steady clock
DATASET_CLOCK = "work"  # recorded datasets: planner work, repeatable with a seed
# the normalisers of Tables I and II (`metareason evaluate-normaliser` and `reproduce`)
TABLE_NORMALISERS = ("straight_line", "geodesic", "footprint_geodesic", "cnn_net", "cnn",
                     "ground_truth")
GUIDE = "auto"  # guided sampling: on beyond the paper's map size (planner.guide_for), off there
