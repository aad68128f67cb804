"""The published numbers of "Learning When to Quit" (IROS 2021), for side-by-side reports.

Transcribed from the paper's Tables I-III (../shared/seeds); nothing here is measured by us.
"""
from __future__ import annotations

# Table I: CNN accuracy (%) on three predictor environments (800 train / 200 held-out images).
TABLE_1 = {"predictor_1": 88.21, "predictor_2": 96.23, "predictor_3": 94.25}

# Table II (normaliser study, model-based policy on RRT*): mean predicted length (m) and
# utility mean +- 95% CI per normaliser.
TABLE_2_LENGTH = {
    "predictor_1": {"ground_truth": 592.42, "cnn": 542.86, "straight_line": 440.00},
    "predictor_2": {"ground_truth": 701.67, "cnn": 716.72, "straight_line": 622.25},
    "predictor_3": {"ground_truth": 694.68, "cnn": 683.66, "straight_line": 622.25},
}
TABLE_2_UTILITY = {
    "predictor_1": {"ground_truth": (0.63, 0.09), "cnn": (0.58, 0.08), "straight_line": (0.39, 0.08)},
    "predictor_2": {"ground_truth": (0.70, 0.00), "cnn": (0.65, 0.11), "straight_line": (0.40, 0.00)},
    "predictor_3": {"ground_truth": (0.67, 0.00), "cnn": (0.66, 0.01), "straight_line": (0.60, 0.09)},
}

# Table II (model estimation): held-out loss and estimation time (s) per feature set
# (4,500 training profiles); None: "more than a day" / not reported.
TABLE_2_MODEL = {
    "none": (1.84, 0.41), "t": (1.79, 2.53), "t,q": (0.22, 10.64),
    "t,q,q_prev": (0.19, 2858.63), "t,q,slope": (0.10, 11933.72),
    "t,q,slope,flatness": (0.03, None), "t,slope,flatness": (1.79, None),
}

# Table III: mean utility and 95% CI per planner, w and method.
_M = ("oracle", "model_based", "mlp", "rnn", "fixed_time", "fixed_quality")
_T3 = {
    "RRTstar": {
        0.8: (0.677, 0.008, 0.663, 0.010, 0.658, 0.014, 0.670, 0.006, 0.575, 0.016, 0.634, 0.011),
        0.6: (0.442, 0.008, 0.414, 0.012, 0.399, 0.013, 0.401, 0.013, 0.341, 0.014, 0.337, 0.016),
        0.4: (0.244, 0.006, 0.168, 0.015, 0.195, 0.008, 0.191, 0.010, 0.176, 0.008, 0.010, 0.019),
        0.2: (0.096, 0.004, 0.031, 0.016, 0.079, 0.004, 0.074, 0.004, 0.072, 0.004, -0.283, 0.031),
    },
    "PRMstar": {
        0.8: (0.718, 0.002, 0.702, 0.003, 0.697, 0.003, 0.698, 0.003, 0.662, 0.004, 0.674, 0.004),
        0.6: (0.507, 0.002, 0.490, 0.004, 0.489, 0.003, 0.485, 0.004, 0.451, 0.004, 0.396, 0.008),
        0.4: (0.314, 0.002, 0.297, 0.004, 0.292, 0.003, 0.294, 0.003, 0.271, 0.003, 0.118, 0.011),
        0.2: (0.140, 0.001, 0.120, 0.004, 0.125, 0.002, 0.125, 0.002, 0.120, 0.002, -0.344, 0.016),
    },
    "LazyPRMstar": {
        0.8: (0.643, 0.006, 0.591, 0.009, 0.593, 0.008, 0.589, 0.008, 0.559, 0.007, 0.588, 0.009),
        0.6: (0.441, 0.005, 0.376, 0.010, 0.387, 0.006, 0.393, 0.007, 0.361, 0.006, 0.302, 0.010),
        0.4: (0.266, 0.003, 0.201, 0.009, 0.224, 0.004, 0.221, 0.005, 0.216, 0.003, 0.0157, 0.012),
        0.2: (0.117, 0.002, 0.053, 0.009, 0.100, 0.002, 0.100, 0.001, 0.100, 0.002, -0.367, 0.016),
    },
}
TABLE_3 = {p: {w: {m: (row[2 * i], row[2 * i + 1]) for i, m in enumerate(_M)}
               for w, row in rows.items()} for p, rows in _T3.items()}


def table_3_gap(planner: str, w: float, method: str) -> float:
    """The paper's G for a method: (U - U_fixed_time) / (U_oracle - U_fixed_time)."""
    cell = TABLE_3[planner][w]
    base, top = cell["fixed_time"][0], cell["oracle"][0]
    return (cell[method][0] - base) / (top - base)
