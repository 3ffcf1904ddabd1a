"""A tune's trials left RUNNING by a tune that is gone (killed, even with SIGKILL): each trial names
its owner (host, pid and the process's start time, :func:`owner_tag`), and a tune starting on the
same storage fails and queues again those whose owner no longer runs (:func:`recover_orphans`)."""

from __future__ import annotations

import datetime
import os
import socket

from swarmfield.runtime import pid_alive

__all__ = ["ORPHAN_AFTER_S", "owner_tag", "recover_orphans"]


#: A RUNNING trial that names no owner (its tune was killed between asking for it and naming itself,
#: a matter of microseconds) is failed once it is this old, s: no live tune is still that far behind.
ORPHAN_AFTER_S = 60.0


def _started(pid: int) -> str | None:
    """When process ``pid`` started (clock ticks since boot, from /proc), or None where unknown:
    with the pid it names one process, where a pid alone may be reused by another."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[19].decode()
    except (OSError, IndexError):
        return None


def owner_tag() -> str:
    started = _started(os.getpid())
    return f"{socket.gethostname()}:{os.getpid()}" + ("" if started is None else f":{started}")


def _alive(owner: str) -> bool:
    """Whether the tune that ``owner`` names still runs (another machine's are taken as running)."""
    host, _, rest = str(owner).partition(":")
    pid, _, started = rest.partition(":")  # HOST:PID:START (HOST:PID from earlier versions)
    started = started or None
    if host != socket.gethostname():
        return True  # another machine's: not ours to judge
    try:
        pid = int(pid)
    except (TypeError, ValueError):
        return False
    if pid == os.getpid():  # recovery runs before this process asks for any trial: the pid was reused
        return False
    if not pid_alive(pid):
        return False
    return started is None or _started(pid) in (None, started)


def _orphaned(trial) -> bool:
    owner = trial.user_attrs.get("owner")
    if owner is not None:
        return not _alive(owner)
    begun = trial.datetime_start
    if begun is None:
        return True
    now = datetime.datetime.now(begun.tzinfo)
    return (now - begun).total_seconds() >= ORPHAN_AFTER_S


def recover_orphans(study) -> int:
    """RUNNING trials whose tune is gone (killed, even with SIGKILL; its pid maybe reused since):
    marked failed and queued again. Returns how many."""
    from optuna.trial import TrialState

    lost = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if _orphaned(t):
            study._storage.set_trial_user_attr(t._trial_id, "interrupted", True)
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            study.enqueue_trial(t.params, user_attrs={"retry_of": t.number})
            lost += 1
    return lost
