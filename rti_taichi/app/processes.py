"""Child processes of a command (Gerris for ``peer``, the members of a sweep)."""
from __future__ import annotations

import signal


def die_with_parent() -> None:
    """In the child before exec: SIGTERM when the thread that started it ends, however
    the parent process dies (Linux prctl PR_SET_PDEATHSIG; elsewhere nothing), so that a
    killed command leaves no child running on into its folder.  A member of a sweep then
    checkpoints and stops, and a re-run resumes it.  (The signal follows the starting
    *thread*: each is started by a thread that waits for it.)"""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass
