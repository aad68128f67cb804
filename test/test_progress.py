"""Progress on long work: a bar on a terminal, one line per finished stage in a log."""

def test_progress_off_a_terminal_is_one_line_per_stage(capsys):
    from metareason_ros.core.progress import StageLine, progress

    bar = progress(10, "stage a", "ws")  # pytest's stderr is not a terminal
    assert isinstance(bar, StageLine)
    for _ in range(10):
        bar.update(1)
    bar.set_postfix(failures=0)
    bar.close()
    bar.close()  # once only
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("stage a: 10/10 ws in ")
    assert err.rstrip().endswith("failures 0") and "\r" not in err
    assert progress(10, "x", enabled=False) is None
