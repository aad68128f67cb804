"""Import OMPL 1.7.0's Python bindings without its exit-time crash.

``ompl/util/__init__.py`` ctypes-loads a second copy of libompl next to the one the extension
modules link; two copies double-free at interpreter exit (exit code 139/134). The extensions
already resolve their own libompl, so the extra load is skipped by a no-op ``dll_loader``.
Every module that needs OMPL imports it from here.
"""
import ompl

ompl.dll_loader = lambda *args, **kwargs: None

from ompl import base as ob  # noqa: E402
from ompl import geometric as og  # noqa: E402
from ompl import util as ou  # noqa: E402

ou.setLogLevel(ou.LOG_WARN)

__all__ = ["ob", "og", "ou"]
