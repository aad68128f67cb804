"""The package builds with colcon into the layout ROS users rely on, and the CLI runs."""
import json
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)


@pytest.mark.slow
def test_colcon_build_install_layout(tmp_path):
    colcon = shutil.which("colcon", path=BIN) or shutil.which("colcon")
    assert colcon, "colcon is installed by scripts/dev.sh (colcon-common-extensions)"
    proc = subprocess.run(
        [colcon, "--log-base", str(tmp_path / "log"), "build", "--base-paths", ROOT,
         "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    prefix = tmp_path / "install" / "metareason_ros"
    assert (prefix / "share/ament_index/resource_index/packages/metareason_ros").is_file()
    assert (prefix / "share/metareason_ros/package.xml").is_file()
    exe = prefix / "lib/metareason_ros/metareason"
    assert exe.is_file() and os.access(exe, os.X_OK)
    for folder in ("launch", "config", "models"):
        src = os.path.join(ROOT, folder)
        for root, _dirs, files in os.walk(src):
            for f in files:
                rel = os.path.relpath(os.path.join(root, f), ROOT)
                assert (prefix / "share/metareason_ros" / rel).is_file(), rel
    site = list((prefix / "lib").glob("python3*/site-packages/metareason_ros/data/maps"))
    assert site and (site[0] / "two_passages.yaml").is_file()


def _metareason(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "metareason_ros.cli.main", *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def test_cli_help_lists_subcommands():
    """`metareason --help` lists exactly the commands of cli/main.py's table, in its order (a
    command whose module failed to land would be missing), and each one answers --help."""
    import re

    from metareason_ros.cli.main import SUBCOMMANDS

    proc = _metareason("--help")
    assert proc.returncode == 0
    section = proc.stdout.split("<command>", 2)[2].split("\noptions:")[0]
    listed = re.findall(r"^    (\S+)", section, flags=re.M)
    assert listed == list(SUBCOMMANDS), listed
    procs = [subprocess.Popen([sys.executable, "-m", "metareason_ros.cli.main", c, "--help"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              cwd=ROOT) for c in listed]
    for c, p in zip(listed, procs):
        out, err = p.communicate(timeout=180)
        assert p.returncode == 0 and out.startswith(f"usage: metareason {c} "), (c, err[-500:])


@pytest.mark.slow
def test_cli_plan_on_the_sample_map(tmp_path):
    png = tmp_path / "plan.png"
    proc = _metareason("plan", "--running-time", "1.0", "--steps", "50", "--json",
                       "--out", str(png))
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["status"] == "solved" and out["verified"] is True
    assert len(out["profile"]["costs"]) == 51
    assert out["final_cost"] <= out["first_cost"]
    assert png.stat().st_size > 10_000


def test_cli_bad_input_is_a_clear_error(tmp_path):
    proc = _metareason("plan", "--map", str(tmp_path / "missing.yaml"))
    assert proc.returncode == 2
    assert "does not exist" in proc.stderr and "Traceback" not in proc.stderr
    proc = _metareason("plan", "--start", "-5", "250", "0", "--running-time", "0.2")
    # a bad request is an input error: stderr, exit 2, stdout left clean for --json readers
    assert proc.returncode == 2 and "START_OUTSIDE_MAP" in proc.stderr and not proc.stdout
    proc = _metareason("plan", "--start", "a", "250", "0")
    assert proc.returncode == 2 and "--start: expected three finite numbers" in proc.stderr


def _hiding(tmp_path, module):
    """A PYTHONPATH entry that makes ``import module`` fail as if it were not installed."""
    shim = tmp_path / "hide"
    shim.mkdir(exist_ok=True)
    (shim / f"{module}.py").write_text(
        f"raise ModuleNotFoundError(\"No module named '{module}'\", name='{module}')\n")
    env = dict(os.environ, PYTHONPATH=f"{shim}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID="97")
    return env


def test_a_node_without_ompl_says_what_to_install_and_exits_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "metareason_ros.nodes.planner_node",
                           "--ros-args", "-p", "autostart_node:=true"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env=_hiding(tmp_path, "ompl"))
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert lines == ["planner_node: error: a required module is missing: the OMPL Python "
                     "bindings: pip install ompl==1.7.0"], proc.stderr[-2000:]


def test_a_metareasoner_without_torch_falls_back_to_the_geodesic_or_exits_2(tmp_path):
    """normaliser auto: the geodesic, and the log says why; normaliser cnn: one line, exit 2."""
    import signal
    import time

    env = _hiding(tmp_path, "torch")
    cmd = [sys.executable, "-m", "metareason_ros.nodes.metareasoner_node", "--ros-args",
           "-p", "policy:=fraction", "-p", "autostart_node:=true"]
    proc = subprocess.run(cmd + ["-p", "normaliser:=cnn"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, env=env)
    assert proc.returncode == 2, proc.stderr[-2000:]
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "torch" in err[0] and err[0].startswith("metareasoner_node: error"), \
        proc.stderr[-2000:]
    log = tmp_path / "mr.log"
    with open(log, "wb") as f:
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and "ready:" not in log.read_text():
            assert p.poll() is None, log.read_text()[-2000:]
            time.sleep(0.2)
        text = log.read_text()
        assert "normaliser 'geodesic'" in text and "needs torch" in text, text[-2000:]
    finally:
        p.send_signal(signal.SIGINT)
        assert p.wait(30) == 0
