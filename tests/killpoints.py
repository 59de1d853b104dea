"""For tests that kill a writer at each of its steps: child-process code that, once pasted after the child's
own set-up (which defines ``kill_at``), SIGKILLs the process before its ``kill_at``-th os call (open, write,
fsync, close, replace, unlink) and counts the calls in ``calls``."""

KILL_BEFORE_OS_CALL = """
import os as _os, signal as _signal
calls = 0

def _counted(fn):
    def wrapper(*a, **k):
        global calls
        calls += 1
        if calls == kill_at:
            _os.kill(_os.getpid(), _signal.SIGKILL)
        return fn(*a, **k)
    return wrapper

for _name in ("open", "write", "fsync", "close", "replace", "unlink"):
    setattr(_os, _name, _counted(getattr(_os, _name)))
"""
