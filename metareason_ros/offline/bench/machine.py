"""The machine a benchmark ran on, as every benchmark's JSON records it."""
from __future__ import annotations

import os
import platform
import time


def machine_info() -> dict:
    return {"python": platform.python_version(), "cpus": os.cpu_count(),
            "machine": platform.machine(), "date": time.strftime("%Y-%m-%d")}
