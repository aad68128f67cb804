"""The figures of README.md and docs/ that come from reports/ are what offline/docs_render.py
renders from the committed JSON: a doc edited by hand, or a report regenerated without
re-rendering, fails here."""
import json
import os
import shutil

import pytest

from metareason_ros.offline import docs_render as render_docs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_committed_docs_are_what_the_reports_render():
    stale = [p for p, (old, new) in render_docs.render_all().items() if old != new]
    assert not stale, (f"{stale} differ from reports/: run `.venv/bin/python -m "
                       "metareason_ros.offline.docs_render` (or `--check` to see the lines)")


def test_check_exits_1_on_a_changed_report_and_names_the_line(tmp_path, capsys):
    reports = tmp_path / "reports"
    shutil.copytree(os.path.join(ROOT, "reports"), reports)
    t3 = json.loads((reports / "table3.json").read_text())
    cell = t3["table3"]["RRTstar"]["0.8"]["fixed_time"]
    cell["mean"] += 0.1
    (reports / "table3.json").write_text(json.dumps(t3))
    docs = render_docs.render_all(str(reports))
    old, new = docs["docs/design.md"]
    assert f"{cell['mean']:.3f} ± {cell['ci']:.3f}" in new and old != new
    assert docs["docs/results.md"][0] != docs["docs/results.md"][1]  # Table III's row
    assert render_docs.main(["--check", "--reports", str(reports)]) == 1
    out = capsys.readouterr().out
    assert "docs/design.md: differs" in out
    assert f"+  time on RRT\\* at w = 0.8: {cell['mean']:.3f}" in out  # the line, as rendered


def test_a_figure_matches_across_a_reflowed_line_and_only_its_numbers_change():
    fig = render_docs.Figure("x.md", "mean G {0:.3f} ({1:d} cells)", lambda r: (0.25, 12))
    text = "The method's mean G 0.181\n(11 cells) is low."
    assert render_docs.render_figure(text, fig, None) == \
        "The method's mean G 0.250\n(12 cells) is low."


def test_a_figure_missing_from_its_doc_or_there_twice_is_an_error():
    fig = render_docs.Figure("x.md", "mean G {0:.3f}", lambda r: (0.25,))
    for text in ("no figure here", "mean G 0.1 and mean G 0.2"):
        with pytest.raises(render_docs.RenderError, match="x.md: the figure template"):
            render_docs.render_figure(text, fig, None)


def test_a_block_without_a_renderer_is_an_error():
    text = "<!-- render:nonesuch -->\nold\n<!-- /render:nonesuch -->\n"
    with pytest.raises(render_docs.RenderError, match="no renderer named 'nonesuch'"):
        render_docs.render_blocks(text, "x.md", None, set())


def test_readme_stays_short():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        lines = f.read().count("\n")
    assert lines <= 300, f"README.md has {lines} lines (at most 300: move detail into docs/)"
