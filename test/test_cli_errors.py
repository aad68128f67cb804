"""Bad input to every command is an input error: exit code 2, one message on stderr naming the
bad option, no traceback, nothing written. The commands run as real processes, all at once
(each is quick: the checks come before any work)."""
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(ROOT, "data", "published", "predictor_1")
GEN = ["--planner", "RRTstar", "--running-time", "0.1", "--steps", "5"]


def cases(tmp):
    missing = os.path.join(tmp, "no_such_dir")
    out = os.path.join(tmp, "out")
    return [
        # (argv, text stderr must hold, a path that must not have been created)
        (["generate", "--env", "two_passages", *GEN, "--workspaces", "abc", "--out", out],
         "argument --workspaces: invalid int value: 'abc'", out),
        (["generate", "--env", "nowhere", *GEN, "--workspaces", "2", "--out", out],
         "--env: unknown distribution 'nowhere'", out),
        (["evaluate", "--data", DATA, "--models", missing],
         f"--models: {missing} is not a directory", None),
        (["evaluate", "--data", DATA, "--models", os.path.join(ROOT, "models"), "--w", "1.5",
          "--json", out], "--w: each trade-off must lie strictly between 0 and 1, got 1.5",
         out),
        (["evaluate", "--data", DATA, "--models", "models", "--w", "x"],
         "argument --w: invalid float value: 'x'", None),
        (["demo", "--w", "1.5"], "--w: must be in [0, 1], got 1.5", None),
        (["demo", "--domain-id", "500"], "--domain-id: must be 0..101, got 500", None),
        (["demo", "--steps", "abc"], "argument --steps: invalid int value: 'abc'", None),
        (["plot", "profiles", "--data", missing, "--out", out],
         f"--data: '{missing}' is not a dataset", out),
        (["plot", "workspaces", "--per-env", "0", "--out", out],
         "--per-env: must be >= 1, got 0", out),
        (["evaluate-normaliser", "--data", missing, "--json", out],
         f"--data: '{missing}' is not a dataset", out),
        (["evaluate-normaliser", "--data", DATA, "--w", "abc"],
         "argument --w: invalid float value: 'abc'", None),
        (["bench", "nonsense"], "argument <target>: invalid choice: 'nonsense'", None),
        (["bench", "planner", "--quick", "--out", out, "--planners"],
         "argument --planners: expected at least one argument", out),
        (["reproduce", "--only", "nonsense"], "argument --only: invalid choice: 'nonsense'",
         None),
        (["reproduce", "--quick", "--workspaces", "0", "--out", out],
         "--workspaces: must be >= 1, got 0", out),
        (["reproduce", "--quick", "--runs", "-1", "--out", out], "--runs: must be >= 1, got -1",
         out),
    ]


def test_bad_options_exit_2_naming_the_option(tmp_path):
    todo = cases(str(tmp_path))
    procs = [subprocess.Popen([sys.executable, "-m", "metareason_ros.cli.main", *argv],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=ROOT) for argv, _, _ in todo]
    wrong = []
    for proc, (argv, text, created) in zip(procs, todo):
        stdout, stderr = proc.communicate(timeout=300)
        command = argv[0]
        ok = (proc.returncode == 2 and text in stderr and "Traceback" not in stderr
              and f"metareason {command}" in stderr  # says which command refused it
              and (created is None or not os.path.exists(created)))
        if not ok:
            wrong.append((argv, proc.returncode, stderr[-600:], stdout[-300:]))
    assert not wrong, "\n\n".join(map(str, wrong))
