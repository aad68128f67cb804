"""Render the figures of README.md and docs/*.md that come from a report in reports/, so that
the docs cannot drift from the JSON they cite (test/test_docs_render.py fails when they do).

    .venv/bin/python -m metareason_ros.offline.docs_render          # rewrite the docs from reports/
    .venv/bin/python -m metareason_ros.offline.docs_render --check  # exit 1, name each stale figure

Two kinds of rendered text:
- blocks: whatever stands between `<!-- render:NAME -->` and `<!-- /render:NAME -->` (tables);
- inline figures: a template such as "fixed time on RRT\\* at w = 0.8: {0:.3f} ± {1:.3f}" that
  must occur once in its file (any whitespace matches any whitespace, so a reflowed paragraph
  still matches); only the numbers in it are rewritten.
Every name, template and value is declared below, beside the JSON it reads.
"""
from __future__ import annotations

import argparse
import contextlib
import difflib
import io
import json
import os
import re
import statistics
import sys
from dataclasses import dataclass
from typing import Callable

from metareason_ros.offline.evaluation import paper, table3_docs

# the repository root (README.md, docs/, reports/, scripts/): two folders above this file
ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
PLANNERS = ("RRTstar", "PRMstar", "LazyPRMstar")
PLANNER_MD = {"RRTstar": "RRT\\*", "PRMstar": "PRM\\*", "LazyPRMstar": "Lazy PRM\\*"}
STUDY = ("bugtrap", "forest", "maze", "rooms", "two_passages")
PREDICTORS = ("predictor_1", "predictor_2", "predictor_3")


class RenderError(Exception):
    """A doc and the renderers disagree on what is to be rendered (not a stale figure)."""


class Reports:
    """The JSON files of one reports/ folder, each read once."""

    def __init__(self, folder: str):
        self.folder = folder
        self._cache: dict = {}

    def __getitem__(self, name: str):
        if name not in self._cache:
            path = os.path.join(self.folder, name)
            with open(path, encoding="utf-8") as f:
                self._cache[name] = f.read() if name.endswith(".md") else json.load(f)
        return self._cache[name]


# ----------------------------------------------------------------------------- blocks


def _table(header: list, rows: list) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _table3_script():
    """offline/evaluation/table3_docs.py, which prints Table III, its mean-G table and Table
    IIb."""
    return table3_docs


def _printed(fn, *args) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        fn(*args)
    return out.getvalue()


def table3(r: Reports) -> str:
    text = _printed(_table3_script().main, os.path.join(r.folder, "table3.json"))
    return text.strip().split("\n\n")[0]


def table3_mean_g(r: Reports) -> str:
    text = _printed(_table3_script().main, os.path.join(r.folder, "table3.json"))
    return text.strip().split("\n\n")[1]


def table2b(r: Reports) -> str:
    text = _printed(_table3_script().table2, os.path.join(r.folder, "table3.json"))
    return text.strip().split("\n\n")[0]


def table1(r: Reports) -> str:
    t1 = r["normaliser.json"]["table_1"]
    names = ("straight_line", "geodesic", "footprint_geodesic", "cnn_net", "cnn", "ground_truth")
    rows = []
    for dist in sorted(t1["cnn"]["per_distribution"]):
        cnn = t1["cnn"]["per_distribution"][dist]
        rows.append([dist, f"{paper.TABLE_1[dist]:.2f}" if dist in paper.TABLE_1 else "-"]
                    + [f"{t1[n]['per_distribution'][dist]['accuracy']:.2f}" for n in names]
                    + [f"{cnn['floor_binds']} of {cnn['n']}"])
    return _table(["distribution", "paper CNN", *names, "floor decides"], rows)


def table2a(r: Reports) -> str:
    n = r["normaliser.json"]
    names = ("ground_truth", "cnn", "cnn_net", "footprint_geodesic", "geodesic", "straight_line")
    rows = []
    for dist in sorted(d for d in n["table_2"] if not d.startswith("_")):
        cells = []
        for name in names:
            u = n["table_2"][dist][name]["0.8"]
            length = n["table_1"][name]["per_distribution"][dist]["mean_predicted"]
            cells.append(f"{length:.0f} / {u['mean']:.3f} ± {u['ci95']:.3f}")
        rows.append([dist, *cells])
    return _table(["distribution", *names], rows)


BUDGET_METHODS = ("dos", "model_based", "mlp", "rnn", "best_fixed_time", "fixed_time", "oracle",
                  "full_budget")


def budget_g_table(r: Reports) -> str:
    s = r["budget_study.json"]
    rows = []
    for b in sorted(s["mean_G"], key=float):
        rows.append([f"{b} s"] + [
            f"{s['mean_G'][b][m]:.2f} / {s['mean_G_best_fixed_time'][b][m]:.2f} / "
            f"{s['mean_planning_time_s'][b][m]:.2f} s" for m in BUDGET_METHODS])
    return _table(["budget", *BUDGET_METHODS], rows)


def _mean_u(s: dict, b: str, method: str) -> float:
    cells = [s["budgets"][b][p][w]["methods"][method]["U"]
             for p in s["budgets"][b] for w in s["budgets"][b][p]]
    return statistics.fmean(cells)


README_BUDGET = (("oracle", "oracle"), ("dos", "DOS"), ("fixed_time", "fixed time"),
                 ("cost_convergence_tuned", "CostConvergence tuned"),
                 ("cost_convergence_default", "CostConvergence default"),
                 ("full_budget", "timeout"))


def budget_time_table(r: Reports) -> str:
    s = r["budget_study.json"]
    rows = [[f"{b} s"] + [f"{s['mean_planning_time_s'][b][m]:.2f} s ({_mean_u(s, b, m):.3f})"
                          for m, _ in README_BUDGET]
            for b in sorted(s["mean_planning_time_s"], key=float)]
    return _table(["budget", *(label for _, label in README_BUDGET)], rows)


def budget_instances_table(r: Reports) -> str:
    """The budget study for k instances (`budget-study --instances k`) beside the single-run
    one: mean U over the 12 cells (G against fixed time / the best fixed time), and DOS's
    planning time."""
    studies = {"1": r["budget_study.json"], "2": r["budget_study_k2.json"],
               "4": r["budget_study_k4.json"]}
    rows = []
    for k, s in studies.items():
        for b in sorted(s["mean_G"], key=float):
            g = lambda m: f"{s['mean_G'][b][m]:.2f} / {s['mean_G_best_fixed_time'][b][m]:.2f}"  # noqa: E731
            rows.append([k, f"{b} s"] + [f"{_mean_u(s, b, m):.3f}" for m in
                                         ("oracle", "fixed_time", "full_budget")]
                        + [f"{_mean_u(s, b, m):.3f} ({g(m)})" for m in ("dos", "model_based")]
                        + [f"{s['mean_planning_time_s'][b]['dos']:.2f} s"])
    return _table(["k", "budget", "oracle", "fixed time", "timeout", "DOS (G / G best fixed)",
                   "model-based (G / G best fixed)", "DOS planning time"], rows)


def parallel_u_table(r: Reports) -> str:
    """`metareason parallel-study`: mean U per k (G against fixed time / the best fixed time)
    and the first solution's time from the request."""
    d = r["parallel.json"]
    u, g, gb = d["mean_U"], d["mean_G"], d["mean_G_best_fixed_time"]
    rows = []
    for k in sorted(u, key=int):
        rows.append([k, f"{u[k]['oracle']:.3f}", f"{u[k]['fixed_time']:.3f}"] + [
            f"{u[k][m]:.3f} ({g[k][m]:.3f} / {gb[k][m]:.3f})"
            for m in ("best_fixed_time", "dos_shipped", "dos", "model_based_shipped",
                      "model_based")] + [f"{d['mean_first_solution_time_s'][k]:.3f} s"])
    return _table(["k", "oracle", "fixed time", "best fixed time", "DOS shipped",
                   "DOS retrained", "model-based shipped", "model-based retrained",
                   "first solution"], rows)


def parallel_cost_table(r: Reports) -> str:
    """Path cost over the optimum at the stop, planning time after the first solution (from
    the request)."""
    d = r["parallel.json"]
    c, t, tr = d["mean_cost_over_optimum"], d["mean_planning_time_s"], \
        d["mean_time_from_request_s"]
    methods = ("oracle", "fixed_time", "best_fixed_time", "dos_shipped", "dos", "model_based")
    rows = [[k] + [f"{c[k][m]:.3f}, {t[k][m]:.3f} s ({tr[k][m]:.3f} s)" for m in methods]
            for k in sorted(c, key=int)]
    return _table(["k", "oracle", "fixed time", "best fixed time", "DOS shipped",
                   "DOS retrained", "model-based retrained"], rows)


K4_VARIANTS = ("parallel_k4/default.json", "parallel_k4/min_steps_1000.json",
               "parallel_k4/min_steps_1000_members_8.json", "parallel.json")


def parallel_k4_training_table(r: Reports) -> str:
    """The k = 4 DOS training options tried: out-of-fold validation G against best fixed time
    per planner (the steps its last member ran), their mean, and the held-out mean G."""
    rows = []
    for name in K4_VARIANTS:
        d = r[name]
        st = d["instances"]["4"]
        vals, cells = [], []
        for p in PLANNERS:
            t = st[p]["training"]["dos"]
            vals.append(t["validation_G_best_fixed_time"])
            cells.append(f"{t['validation_G_best_fixed_time']:.3f} ({t['steps_run']})")
        opts = st[PLANNERS[0]]["training"]["dos"].get("opts") or {}
        label = ", ".join(f"{k}={v}" for k, v in sorted(opts.items())) or "shipped settings"
        rows.append([f"`{name}`", label] + cells + [f"{sum(vals) / len(vals):.3f}",
                                                   f"{d['mean_G']['4']['dos']:.3f}"])
    return _table(["report", "DOS options at k = 4"] + [f"validation G {p} (steps)"
                                                         for p in PLANNERS]
                  + ["validation mean", "held-out mean G vs fixed time"], rows)


def budget_shape_table(r: Reports) -> str:
    shape = r["budget_study.json"]["profile_shape"]
    lo, hi = min(shape, key=float), max(shape, key=float)
    rows = []
    for p in PLANNERS:
        a, b = shape[lo][p], shape[hi][p]
        rows.append([p, f"{a['mean_improvements']:.1f} / {b['mean_improvements']:.1f}",
                     f"{a['mean_total_rise']:.2f} / {b['mean_total_rise']:.2f}",
                     f"{100 * a['dominant_jump_fraction']:.0f}% / "
                     f"{100 * b['dominant_jump_fraction']:.0f}%",
                     f"{b['largest_rise_t_mean']:.2f} ({b['largest_rise_t_sd']:.2f})"])
    return _table(["planner", f"improvements per run, {lo} / {hi} s",
                   f"whole rise of q, {lo} / {hi} s", f"one dominant jump, {lo} / {hi} s",
                   f"the largest rise comes at t (sd), {hi} s"], rows)


def bench_clock_table(r: Reports) -> str:
    v3 = r["bench_clock.json"]["summary"]["v3"]
    rows = []
    for p in PLANNERS:
        one, two, five = v3[p]["1"], v3[p]["2"], v3[p]["5"]
        median = f"{five['vs_1s_median']:.2f}"
        if abs(float(median) - 1) <= 0.15 + 1e-9:  # within the target: bold
            median = f"**{median}**"
        rows.append([PLANNER_MD[p], f"{one['cpu_per_clock_s_median']:.2f}",
                     f"{median} ({five['vs_1s_min']:.2f}-{five['vs_1s_max']:.2f})",
                     f"{two['vs_1s_median']:.2f}"])
    return _table(["planner", "CPU / clock s at 1 s (median)", "5 s over 1 s: median (min-max)",
                   "2 s over 1 s: median"], rows)


def _ms(v: float) -> str:
    return "< 0.01" if v < 0.01 else f"{v:.1f}" if v < 100 else f"{v:.0f}"


def bench_normaliser_table(r: Reports) -> str:
    b = r["bench_normaliser.json"]
    names = (("straight_line", "straight line"), ("geodesic", "geodesic"),
             ("footprint_geodesic", "footprint geodesic"),
             ("cnn_net", "CNN network alone (`cnn_net`)"),
             ("cnn", "CNN as the nodes use it (`cnn`: the network floored by the footprint "
                     "geodesic)"))
    rows = []
    for key, label in names:
        v = b[key]
        per_request = f"{_ms(v['predict_ms_p50'])} / {_ms(v['predict_ms_p99'])} ms"
        if key == "cnn":
            ok = "met" if v["predict_ms_p99"] <= 20 else "**missed**"
            per_request = (f"{_ms(v['predict_ms_p50'])} / **{_ms(v['predict_ms_p99'])} ms** "
                           f"(target 20 ms: {ok})")
        rows.append([label, per_request,
                     f"{_ms(v['new_map_ms_p50'])} / {_ms(v['new_map_ms_p99'])} ms",
                     f"{_ms(v['prepare_ms_p50'])} / {_ms(v['prepare_ms_p99'])} ms"])
    return _table(["normaliser", "per request, map prepared when it arrived (p50 / p99)",
                   "on a map never seen before (p50 / p99)", "`prepare` per map (p50 / p99)"],
                  rows)


def _profile_stats(r: Reports, original: bool = False) -> dict:
    """{distribution: {planner: stats}} of offline.generation.profile_stats's JSON (reruns or
    not)."""
    name = "profile_stats_original.json" if original else "profile_stats.json"
    return {os.path.basename(k): v["planners"] for k, v in r[name].items()}


def prm_profiles_table(r: Reports) -> str:
    now, orig = _profile_stats(r), _profile_stats(r, original=True)
    rows = []
    for dist, planners in now.items():
        p, o = planners["PRMstar"], orig[dist]["PRMstar"]
        rows.append([dist, f"{100 * p['on_multiples_of_16']:.1f}%",
                     f"{p['first_improvement_top_step']} "
                     f"({100 * p['first_improvement_top_share']:.1f}%)",
                     f"{100 * o['on_multiples_of_16']:.1f}%, step "
                     f"{o['first_improvement_top_step']} "
                     f"({100 * o['first_improvement_top_share']:.1f}%)"])
    return _table(["distribution", "PRM\\* improvements on multiples of 16 steps",
                   "most common first-improvement step (share of runs)", "the original runs"],
                  rows)


def _prm_shares(r: Reports) -> tuple:
    now, orig = _profile_stats(r), _profile_stats(r, original=True)
    on16 = [100 * v["PRMstar"]["on_multiples_of_16"] for v in now.values()]
    on16_orig = [100 * v["PRMstar"]["on_multiples_of_16"] for v in orig.values()]
    top = [100 * v["PRMstar"]["first_improvement_top_share"] for v in now.values()]
    top_orig = [100 * v["PRMstar"]["first_improvement_top_share"] for v in orig.values()]
    steps = {v["PRMstar"]["first_improvement_top_step"] for v in orig.values()}
    if len(steps) != 1:
        raise RenderError("profile_stats_original.json: the original runs' most common first "
                          f"step differs by distribution ({sorted(steps)}); edit the README")
    return (*_span_values(on16), *_span_values(on16_orig), max(top), steps.pop(),
            *_span_values(top_orig))


def hybridization_table(r: Reports) -> str:
    """offline.studies.hybridization: what OMPL's path hybridization of k instances' paths adds
    to the best one, and what it costs, beside simplifying the best path alone."""
    h = r["hybridization.json"]["headline"]
    rows = []
    for planner in PLANNERS:
        for k in sorted(h[planner], key=int):
            c = h[planner][k]
            pp, dg = c["parallelplan"], c["dense_gaps"]
            rows.append([f"{PLANNER_MD[planner]}, k = {k}"] + [
                f"{100 * v['mean_rel_improvement']:.2f}% / {100 * v['share_improved']:.0f}% / "
                f"{1e3 * v['hybrid_cpu_s_mean']:.1f} ({1e3 * v['hybrid_cpu_s_p95']:.1f}) ms"
                for v in (pp, dg)] + [
                f"{100 * pp['best_simplified_rel_improvement']:.2f}% "
                f"({1e3 * pp['simplify_cpu_s_mean']:.0f} ms)",
                f"{100 * pp['late_planning_gain_per_0.1s']:.2f}% / "
                f"{100 * pp['dataset_gain_per_0.1s_at_0.9_1']:.2f}%",
                f"{pp['dU']['0.8']:+.4f} / {dg['dU']['0.8']:+.4f} / {dg['dU']['0.2']:+.4f}"])
    return _table(["planner, k", "ParallelPlan's hybrid: shorter by / cases improved / CPU mean "
                   "(p95)", "dense, across gaps: the same", "simplifying the best path alone",
                   "0.1 s more planning, late: these runs / datasets",
                   "U gained: ParallelPlan w 0.8 / dense w 0.8 / dense w 0.2"], rows)


ROUTE_PLANNERS = {"RRTstar": "RRT\\*", "InformedRRTstar": "Informed RRT\\*",
                  "PRMstar": "PRM\\*", "LazyPRMstar": "Lazy PRM\\*", "BITstar": "BIT\\*"}


def bench_routes_table(r: Reports) -> str:
    """`metareason bench routes`: per map size and planner, plain / guided."""
    d = r["bench_routes.json"]
    rows = []
    for name, entry in d["maps"].items():
        s = entry["summary"]
        for p, label in ROUTE_PLANNERS.items():
            off, on = s.get(f"{p}/off"), s.get(f"{p}/on")
            if off is None or on is None:
                continue

            def f(v, spec):
                return "n/a" if v is None else format(v, spec)

            rows.append([name, label,
                         f"{off['first_solutions']} / {on['first_solutions']} of {on['routes']}",
                         f"{f(off['first_solution_s_median'], '.2f')} / "
                         f"{f(on['first_solution_s_median'], '.2f')}",
                         f"{f(off['final_over_best_known_median'], '.2f')} / "
                         f"{f(on['final_over_best_known_median'], '.2f')}",
                         f"{f(off['wall_over_budget_p95_s'], '+.2f')} / "
                         f"{f(on['wall_over_budget_p95_s'], '+.2f')}"])
    return _table(["map", "planner", "first solutions (plain / guided)",
                   "time to first, median s", "final / best known, median",
                   "wall - budget, p95 s"], rows)


BLOCKS: dict[str, Callable[[Reports], str]] = {
    "table1": table1, "table2a": table2a, "table3": table3, "table3-mean-g": table3_mean_g,
    "table2b": table2b, "budget-g": budget_g_table, "budget-time": budget_time_table,
    "budget-shape": budget_shape_table, "bench-clock": bench_clock_table,
    "bench-normaliser": bench_normaliser_table, "prm-profiles": prm_profiles_table,
    "hybridization": hybridization_table, "budget-instances": budget_instances_table,
    "parallel-u": parallel_u_table, "parallel-cost": parallel_cost_table,
    "parallel-k4-training": parallel_k4_training_table, "bench-routes": bench_routes_table,
}

# ----------------------------------------------------------------------------- inline figures


@dataclass(frozen=True)
class Figure:
    """One sentence fragment of a doc whose numbers come from a report."""

    path: str
    template: str  # str.format fields with a format spec each, e.g. "{0:.3f}"
    values: Callable[[Reports], tuple]


def _clock_spread(r: Reports) -> tuple:
    """The repeat whose CPU time varied most: its ratio, problem, planner, budget, times."""
    run = max(r["bench_clock.json"]["runs"],
              key=lambda x: max(x["cpu_s_all"]) / min(x["cpu_s_all"]))
    c = run["cpu_s_all"]
    name, index = run["problem"].split(":")
    return (max(c) / min(c), f"{name} {index}", PLANNER_MD[run["planner"]], run["budget"],
            *c)


def _acc(r: Reports, name: str, dists) -> list:
    per = r["normaliser.json"]["table_1"][name]["per_distribution"]
    return [per[d]["accuracy"] for d in dists]


def _paper_t1() -> list:
    return list(paper.TABLE_1.values())


def _t3(r: Reports, planner: str, w: str, method: str) -> dict:
    return r["table3.json"]["table3"][planner][w][method]


def _summary(r: Reports, method: str, key: str = "mean_G_fixed_time") -> float:
    return r["table3.json"]["summary"][method][key]


def _budget_g(r: Reports, key: str, method: str = "dos") -> tuple:
    s = r["budget_study.json"][key]
    return tuple(s[b][method] for b in sorted(s, key=float))


def _saved(r: Reports) -> tuple:
    t = r["budget_study.json"]["mean_planning_time_s"]["5"]
    return (t["full_budget"] - t["dos"], t["cost_convergence_default"] - t["dos"],
            t["cost_convergence_tuned"] - t["dos"])


def _reproduce_s(r: Reports) -> tuple:
    m = re.search(r"wall time (\d+) s", r["REPORT.md"])
    return (int(m.group(1)), int(m.group(1)) / 3600)


def _models_g(r: Reports) -> tuple:
    """Mean G of the 5 s and the 1 s set against the 5 s fixed time: DOS, model-based."""
    g = r["budget5_models.json"]["mean_G_vs_5s_fixed_time"]
    return g["dos"]["5s"], g["dos"]["1s"], g["model_based"]["5s"], g["model_based"]["1s"]


def _models_5s(r: Reports) -> tuple:
    s = r["budget5_models_5s.json"]["summary"]
    return (s["dos"]["mean_G_fixed_time"], s["dos"]["mean_G_best_fixed_time"],
            s["model_based"]["mean_G_fixed_time"], s["model_based"]["mean_G_best_fixed_time"])


def _load(r: Reports) -> tuple:
    la = r["bench_clock.json"]["load_average_1min"]
    return la["start"], la["end"], r["bench_clock.json"]["cpus"]


def _clock_medians(r: Reports) -> tuple:
    v3 = r["bench_clock.json"]["summary"]["v3"]
    return tuple(v3[p]["5"]["vs_1s_median"] for p in PLANNERS)


def _lazy_v2_v3(r: Reports) -> tuple:
    s = r["bench_clock_lazy_v2_v3.json"]["summary"]
    lazy = [s[model]["LazyPRMstar"]["5"]["vs_1s_median"] for model in ("v3", "v2")]
    return tuple(lazy)


def _rrt_v2(r: Reports) -> dict:
    return r["bench_clock_rrt_v2.json"]["summary"]["v2"]["RRTstar"]


def _span_values(values) -> tuple:
    return min(values), max(values)


def _unit_cost(r: Reports) -> tuple:
    """References, the whole workspace, RRT*'s reference, sampling + C-space, one run each."""
    u = r["unit_cost.json"]
    return (sum(v for k, v in u.items() if k.startswith("reference_")), u["per_workspace_s"],
            u["reference_RRTstar_s"], u["sample_s"] + u["cspace_s"],
            sum(v for k, v in u.items() if k.startswith("run_")))


def _sizes(r: Reports) -> tuple:
    cells = [p for d in r["dataset_sizes.json"]["distributions"].values()
             for p in d["planners"].values()]
    return (*_span_values([c["training_profiles"] for c in cells]),
            *_span_values([c["held_out_profiles"] for c in cells]))


def _clock_rrt_range(r: Reports) -> tuple:
    five = r["bench_clock.json"]["summary"]["v3"]["RRTstar"]["5"]
    return five["vs_1s_min"], five["vs_1s_max"]


def _speed(r: Reports) -> tuple:
    n = r["bench_normaliser.json"]["cnn"]
    return (r["bench_policies.json"]["estimate_s"]["t,q,q_prev,slope,flatness"],
            r["bench_ros.json"]["decision_round_trip_ms_p99"], n["predict_ms_p99"],
            n["prepare_ms_p99"] / 1000)


def _map_scale(r: Reports) -> tuple:
    """16 M-cell building in band mode: build, 1% update, MB; slope; the paper maps' builds."""
    d = r["bench_map.json"]
    big = next(x for x in d["synthetic"] if x["kind"] == "building" and x["mode"] == "band"
               and x["cells"] == 16_000_000)
    paper = {x["mode"]: x for x in d["paper_maps"] if x["distribution"] == "two_passages"}
    return (big["build_s"], big["update_1pct_s"], big["structure_bytes"] / 1e6,
            d["loglog_slopes_band"]["building"]["build_s"], paper["cube"]["build_s"],
            paper["band"]["build_s"])


def _map_node(r: Reports) -> tuple:
    row = next(x for x in r["bench_map_node.json"]["runs"] if x["cells"] == 16_000_000)
    return (row["first_answer_after_map_s"], row["first_planning_s"],
            row["answer_after_update_s"], row["update_planning_s"],
            row["peak_rss_bytes_total"] / 1e6)


def _parallel(r: Reports) -> tuple:
    """Shipped DOS's mean U at k = 1, 2, 4; the retrained DOS's G at k = 4."""
    u, g = r["parallel.json"]["mean_U"], r["parallel.json"]["mean_G"]
    return (u["1"]["dos_shipped"], u["2"]["dos_shipped"], u["4"]["dos_shipped"],
            u["2"]["fixed_time"] - u["1"]["fixed_time"], g["4"]["dos"])


def _instances_node(r: Reports) -> tuple:
    s = r["bench_instances.json"]["summary"]
    return (s["1"]["mean_U"], s["2"]["mean_U"], s["1"]["worker_cpu_per_planning_s"],
            s["2"]["worker_cpu_per_planning_s"])


def _costmap(r: Reports) -> tuple:
    c = r["bench_costmap.json"]
    return (c["answer_s_p50"], c["answer_s_p95"], c["static_answer_s_p50"],
            c["static_answer_s_p95"])


README, DESIGN, RESULTS, BENCH = "README.md", "docs/design.md", "docs/results.md", \
    "docs/benchmarks.md"

FIGURES = (
    # Table III (reports/table3.json)
    Figure(DESIGN, "time on RRT\\* at w = 0.8: {0:.3f} ± {1:.3f}, `reports/table3.json`",
           lambda r: (_t3(r, "RRTstar", "0.8", "fixed_time")["mean"],
                      _t3(r, "RRTstar", "0.8", "fixed_time")["ci"])),
    Figure(README, "mean G over 12 cells: `dos` {0:.3f} ({1:.3f} against the best fixed time), "
           "model-based {2:.3f}, MLP {3:.3f}, best fixed time {4:.3f}",
           lambda r: (_summary(r, "dos"), _summary(r, "dos", "mean_G_best_fixed_time"),
                      _summary(r, "model_based"), _summary(r, "mlp"),
                      _summary(r, "best_fixed_time"))),
    # Table I (reports/normaliser.json)
    Figure(DESIGN, "gives the geodesic {0:.2f}% on forest (`reports/normaliser.json`)",
           lambda r: tuple(_acc(r, "geodesic", ["forest"]))),
    Figure(README, "is {0:.2f}-{1:.2f}% accurate on the predictor distributions (the paper's CNN: "
           "{2:.2f}-{3:.2f}%) and {4:.2f}-{5:.2f}% on the five study distributions",
           lambda r: (min(_acc(r, "cnn", PREDICTORS)), max(_acc(r, "cnn", PREDICTORS)),
                      min(_paper_t1()), max(_paper_t1()), min(_acc(r, "cnn", STUDY)),
                      max(_acc(r, "cnn", STUDY)))),
    # the work clock (reports/bench_clock*.json)
    Figure(README, "medians of four problems: RRT\\* {0:.2f}, PRM\\* {1:.2f}, Lazy PRM\\* {2:.2f}",
           _clock_medians),
    Figure(README, "1-minute load average {0:.2f} at the start and {1:.2f} at the end on {2:d} "
           "cores", _load),
    Figure(BENCH, "1-minute load average {0:.2f} at the start and {1:.2f} at the end on {2:d} "
           "cores", _load),
    Figure(README, "`reports/bench_clock_lazy_v2_v3.json` read {0:.2f} for Lazy PRM\\* on `v3` "
           "and {1:.2f} on `v2`", _lazy_v2_v3),
    Figure(README, "RRT\\*'s 5 s over 1 s ranges {0:.2f}-{1:.2f} over the four bench problems",
           _clock_rrt_range),
    Figure(README, "CPU time varied by up to {0:.2f} times between repeats", _clock_spread),
    Figure(BENCH, "CPU time varied by up to {0:.2f} times between repeats ({1:s}, {2:s} at "
           "{3:g} s: {4:.2f}, {5:.2f} and {6:.2f} s)", _clock_spread),
    Figure(BENCH, "reports/bench_clock_rrt_v2.json` read {0:.2f} CPU seconds per v2 second (the "
           "median of its 1, 2 and 5 s medians)", lambda r: (statistics.median(
               _rrt_v2(r)[b]["cpu_per_clock_s_median"] for b in ("1", "2", "5")),)),
    Figure(BENCH, "In that run, on v2's model, RRT\\*'s 5 s over 1 s read {0:.2f}",
           lambda r: (_rrt_v2(r)["5"]["vs_1s_median"],)),
    Figure(BENCH, "Lazy PRM\\*'s `v3` model read {0:.2f} here and {1:.2f} in "
           "`reports/bench_clock_lazy_v2_v3.json`",
           lambda r: (r["bench_clock.json"]["summary"]["v3"]["LazyPRMstar"]["5"]["vs_1s_median"],
                      _lazy_v2_v3(r)[0])),
    Figure(BENCH, "one `v1` second at 1 s was {0:.2f} (RRT\\*) and {1:.2f} (Lazy PRM\\*) CPU "
           "seconds there", lambda r: tuple(
               r["bench_clock_v1.json"]["summary"]["v1"][p]["1"]["cpu_per_clock_s_median"]
               for p in ("RRTstar", "LazyPRMstar"))),
    Figure(BENCH, "gives 5 s over 1 s of {0:.2f} for RRT\\*, {1:.2f} for PRM\\* and {2:.1f} for "
           "Lazy PRM\\*", lambda r: tuple(
               r["bench_clock_v1.json"]["summary"]["v1"][p]["5"]["vs_1s_median"]
               for p in PLANNERS)),
    Figure(BENCH, "reads {0:.2f} ({1:.2f}-{2:.2f}) for v2 and {3:.2f} ({4:.2f}-{5:.2f}) for v3",
           lambda r: tuple(
               r["bench_clock_lazy_v2_v3.json"]["summary"][m]["LazyPRMstar"]["5"][k]
               for m in ("v2", "v3") for k in ("vs_1s_median", "vs_1s_min", "vs_1s_max"))),
    Figure(README, "one second of the current clock (`v3`) was the work of {0:.2f}-{1:.2f} CPU "
           "seconds here", lambda r: _span_values([
               v["cpu_per_clock_s_median"] for p in PLANNERS
               for v in r["bench_clock.json"]["summary"]["v3"][p].values()])),
    # the budget study (reports/budget_study.json)
    Figure(README, "DOS's mean G is {0:.2f} / {1:.2f} / {2:.2f} at 1 / 2 / 5 s ({3:.2f} / "
           "{4:.2f} / {5:.2f} against the best fixed time)",
           lambda r: _budget_g(r, "mean_G") + _budget_g(r, "mean_G_best_fixed_time")),
    Figure(README, "at 5 s DOS plans {0:.2f} s less than the timeout, {1:.2f} s less than "
           "CostConvergence with its defaults and {2:.2f} s less than tuned", _saved),
    # PRM* profiles (reports/profile_stats.json, reports/profile_stats_original.json)
    Figure(README, "{0:.1f}-{1:.1f}% of its improvements fall on multiples of 16 steps in the "
           "five study distributions (chance 6.25%; the original runs: {2:.0f}-{3:.0f}%) and no "
           "first-improvement step holds more than {4:.0f}% of the runs (original runs: step "
           "{5:d}, {6:.0f}-{7:.0f}%)", _prm_shares),
    Figure(RESULTS, "2026-12-24, this 2-core VM; {0:.0f} and {1:.0f} s), scored with the recorded",
           lambda r: (r["budget_study_k4.json"]["meta"]["wall_s"],
                      r["budget_study_k2.json"]["meta"]["wall_s"])),
    Figure(RESULTS, "this 2-core VM shared with a CI run; {0:.0f} CPU s)",
           lambda r: (r["hybridization.json"]["meta"]["cpu_s"],)),
    Figure(RESULTS, "RRT\\* and Lazy PRM\\* show {0:.0f}-{1:.0f}%", lambda r: _span_values([
        100 * v[p]["on_multiples_of_16"] for v in _profile_stats(r).values()
        for p in ("RRTstar", "LazyPRMstar")])),
    # one workspace's compute (reports/unit_cost.json)
    Figure(RESULTS, "shows where it goes: {0:.1f} s of {1:.1f} in the two 3 s references "
           "(RRT\\*'s takes {2:.1f} s), {3:.1f} s sampling the problem and building its C-space "
           "map, {4:.1f} s per run of the three planners", _unit_cost),
    # dataset sizes (reports/dataset_sizes.json, reports/table3.json)
    Figure(RESULTS, "(distribution, planner) {0:,d}-{1:,d} training and {2:d}-{3:d} held-out "
           "profiles", lambda r: _sizes(r)),
    Figure(RESULTS, "held-out workspaces in all, {0:d} to {1:d} per distribution",
           lambda r: _span_values([d["held_out_workspaces_all"] for d in
                                   r["dataset_sizes.json"]["distributions"].values()])),
    # the 5 s model set (reports/budget5_models*.json, .md)
    Figure(README, "its DOS has mean G {0:.3f} ({1:.3f} against the best fixed time",
           lambda r: _models_5s(r)[:2]),
    Figure(README, "the 1 s DOS on the same profiles {1:.3f} against the 5 s fixed time",
           _models_g),
    Figure(RESULTS, "DOS's mean G against the 5 s fixed time is {1:.3f} there, the model-based "
           "method's {3:.3f}", _models_g),
    Figure(RESULTS, "DOS has mean G {0:.3f} against fixed time and {1:.3f} against the best "
           "fixed time", _models_5s),
    # timings (reports/REPORT.md, reports/bench_*.json)
    Figure(README, "took {0:,d} s ({1:.1f} h) on 2 cores", _reproduce_s),
    Figure("docs/ros.md", "p50 / p95: {0:.2f} / {1:.2f} s while the costmap updated, against "
           "{2:.2f} / {3:.2f} s", _costmap),
    Figure(README, "build in {0:.2f} s and take a 1% change in {1:.2f} s ({2:.1f} MB; log-log "
           "slope of build time against cells {3:.2f}); the paper's 500 x 500 maps keep their "
           "FFT cube ({4:.2f} s; band mode: {5:.2f} s", _map_scale),
    Figure(README, "answered {0:.2f} s after the map's publication (planning {1:.2f} s of it) "
           "and {2:.2f} s after a 1% update (planning {3:.2f} s), its processes peaking at "
           "{4:.0f} MB", _map_node),
    Figure(README, "shipped DOS's mean U is {0:.3f} / {1:.3f} / {2:.3f} at k = 1 / 2 / 4 "
           "(fixed time gains {3:.3f} at k = 2); retrained on 4-instance profiles its G is "
           "{4:.3f}", _parallel),
    Figure(README, "mean U {0:.3f} with one instance and {1:.3f} with two; the workers used "
           "{2:.2f} and {3:.2f} CPU seconds per second of planning", _instances_node),
    Figure(RESULTS, "(2026-12-20/21: {0:,d} s ({1:.1f} h) once the datasets existed",
           _reproduce_s),
    Figure(README, "model estimation {0:.2f} s; stop round trip {1:.1f} ms p99; CNN {2:.1f} ms "
           "p99 per request (its per-map C-space map {3:.1f} s p99)", _speed),
    Figure(DESIGN, "the C-space map ({0:.2f} s p50 on a 500 x 500 map); each request is one "
           "march on 2 x 2 blocks ({1:.1f} ms p50; `reports/bench_normaliser.json`)",
           lambda r: (r["bench_normaliser.json"]["footprint_geodesic"]["prepare_ms_p50"] / 1000,
                      r["bench_normaliser.json"]["footprint_geodesic"]["predict_ms_p50"])),
)

# ----------------------------------------------------------------------------- rendering

_FIELD = re.compile(r"\{(\d+)(?::([^}]*))?\}")
_NUMBER = r"(-?[0-9][0-9,]*(?:\.[0-9]+)?)"


def _pattern(template: str) -> re.Pattern:
    """The template as a regex: literal text (any whitespace run matching any whitespace run)
    and one capture group per field."""
    parts, pos = [], 0
    for m in _FIELD.finditer(template):
        parts.append(_literal(template[pos:m.start()]))
        spec = m.group(2) or ""
        parts.append(r"(.+?)" if spec.endswith("s") else _NUMBER)
        pos = m.end()
    parts.append(_literal(template[pos:]))
    return re.compile("".join(parts))


def _literal(text: str) -> str:
    return r"\s+".join(re.escape(chunk) for chunk in re.split(r"\s+", text))


def _fields(template: str, values: tuple) -> list:
    return [format(values[int(m.group(1))], m.group(2) or "") for m in _FIELD.finditer(template)]


def render_figure(text: str, fig: Figure, reports: Reports) -> str:
    matches = list(_pattern(fig.template).finditer(text))
    if len(matches) != 1:
        raise RenderError(f"{fig.path}: the figure template {fig.template!r} occurs "
                          f"{len(matches)} times (must be once); edit the doc or the FIGURES "
                          "entry in metareason_ros/offline/docs_render.py")
    m, new = matches[0], _fields(fig.template, fig.values(reports))
    out, pos = [], m.start()
    for i, value in enumerate(new, start=1):
        out.append(text[pos:m.start(i)])
        out.append(value)
        pos = m.end(i)
    return text[:m.start()] + "".join(out) + text[pos:]


_BLOCK = re.compile(r"(?P<open>(?P<indent>[ \t]*)<!-- render:(?P<name>[\w-]+) -->\n)"
                    r"(?P<body>.*?)(?P<close>[ \t]*<!-- /render:(?P=name) -->)", re.S)


def render_blocks(text: str, path: str, reports: Reports, used: set) -> str:
    """Each block's body: a blank line, the rendered text (indented as its opening marker, so a
    table can stand inside a list item), a blank line."""
    def sub(m):
        name = m.group("name")
        if name not in BLOCKS:
            raise RenderError(f"{path}: no renderer named {name!r} (one of {sorted(BLOCKS)})")
        used.add(name)
        body = "\n".join(m.group("indent") + line if line else line
                         for line in BLOCKS[name](reports).rstrip("\n").split("\n"))
        return m.group("open") + "\n" + body + "\n\n" + m.group("close")
    return _BLOCK.sub(sub, text)


def doc_paths() -> list:
    docs = os.path.join(ROOT, "docs")
    return ["README.md"] + sorted(os.path.join("docs", f) for f in os.listdir(docs)
                                  if f.endswith(".md"))


def render_all(reports_dir: str = os.path.join(ROOT, "reports"), root: str = ROOT) -> dict:
    """{path: (committed text, rendered text)} for README.md and docs/*.md."""
    reports, used, out = Reports(reports_dir), set(), {}
    for rel in doc_paths():
        with open(os.path.join(root, rel), encoding="utf-8") as f:
            text = f.read()
        new = render_blocks(text, rel, reports, used)
        for fig in FIGURES:
            if fig.path == rel:
                new = render_figure(new, fig, reports)
        out[rel] = (text, new)
    missing = set(BLOCKS) - used
    if missing:
        raise RenderError(f"renderers with no block in any doc: {sorted(missing)}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if stale")
    ap.add_argument("--reports", default=os.path.join(ROOT, "reports"), help="reports folder")
    args = ap.parse_args(argv)
    try:
        docs = render_all(args.reports)
    except RenderError as exc:
        print(f"render_docs: {exc}", file=sys.stderr)
        return 2
    stale = [p for p, (old, new) in docs.items() if old != new]
    if args.check:
        for p in stale:
            old, new = docs[p]
            print(f"{p}: differs from what metareason_ros.offline.docs_render "
                  "renders from reports/")
            sys.stdout.writelines(difflib.unified_diff(
                old.splitlines(True), new.splitlines(True), f"{p} (committed)",
                f"{p} (rendered)", n=0))
        return 1 if stale else 0
    for p in stale:
        with open(os.path.join(ROOT, p), "w", encoding="utf-8") as f:
            f.write(docs[p][1])
        print(f"rendered {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
