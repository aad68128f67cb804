"""Process helpers shared by the tests that kill and resume real processes."""
import os


def children(pid: int, include_zombies: bool = False) -> list:
    """Process ids whose parent is ``pid`` (from /proc: no procps needed); zombies (exited,
    not yet reaped) only with ``include_zombies``."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", encoding="utf-8") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and (include_zombies or fields[0] != "Z"):
                out.append(int(entry))
    return out


def has_parquet(directory: str) -> bool:
    """Whether ``directory`` holds a finished Parquet shard yet."""
    return os.path.isdir(directory) and any(f.endswith(".parquet") for f in os.listdir(directory))


def signal_when(cmd: list, ready, timeout: float, sig=None) -> tuple:
    """Run ``cmd`` in its own session, send it ``sig`` (SIGINT, Ctrl-C, unless given) once
    ``ready()`` holds, and return (exit status, stderr); its whole process group is killed at
    the end, whatever happens. SIGINT is set back to its default in the child: a test run
    started as a background job inherits it ignored (POSIX shells do that to background jobs)."""
    import signal
    import subprocess
    import time

    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + timeout
        while not ready():
            assert proc.poll() is None, proc.stderr.read()[-2000:]
            assert time.monotonic() < deadline, "not ready in time"
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT if sig is None else sig)
        code = proc.wait(timeout=120)
        return code, proc.stderr.read()
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
