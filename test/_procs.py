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
