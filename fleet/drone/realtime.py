"""Real-time scheduling for the onboard agent: its setpoint loop and MAVSDK's threads woken on time on a busy computer.

    refused = use_realtime_scheduling()  # before MAVSDK starts its threads: they inherit the policy
    if refused:
        print(refused)  # one line; the agent runs on at normal priority

Under the kernel's normal policy a woken thread waits behind the other runnable ones for its turn, milliseconds on
a loaded two-core computer; under SCHED_FIFO it runs at once. The agent is a good real-time citizen: it sleeps
between ticks (a few percent of one core), so it cannot starve the others, and the kernel's real-time throttling
(``/proc/sys/kernel/sched_rt_runtime_us``) would stop a runaway one.
"""

from __future__ import annotations

import os

REALTIME_PRIORITY = 10
"""The agent's SCHED_FIFO priority (1-99): above every normally scheduled process, below the kernel's threaded
interrupt handlers (50 on a PREEMPT_RT kernel), so that the autopilot's serial port is still read before it."""


def use_realtime_scheduling(priority: int = REALTIME_PRIORITY) -> str | None:
    """Put the calling thread, and the threads it starts from now on, under SCHED_FIFO at ``priority``:
    None, or one line saying why that was refused (it then stays at normal priority). Threads started before
    keep their policy (numpy's BLAS pool, started at import, which the agent's small arrays never wake)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return (f"real-time scheduling (SCHED_FIFO {priority}) not permitted: it needs CAP_SYS_NICE or an rtprio limit "
                f"of at least {priority} (ulimit -r); running at normal priority")  # fmt: skip
    except (AttributeError, OSError) as exc:  # not Linux, or a kernel without it
        return f"real-time scheduling (SCHED_FIFO {priority}) unavailable ({exc}); running at normal priority"
    return None
