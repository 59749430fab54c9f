"""The one process supervisor (autopilot.sitl.supervisor), on real processes: READY lines,
stop by PID and process group, adopted PIDs killed at cleanup."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from autopilot.sitl.supervisor import Supervisor
from simlink.contract.ready_line import ReadyTimeout

# prints a READY line with a grandchild's PID (in its process group), then waits forever;
# with "ignore", SIGTERM is ignored so only the group's SIGKILL ends it
CHILD = """
import signal, subprocess, sys, time
if sys.argv[1] == "ignore":
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
grandchild = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
print(f"READY sim 1234 grandchild_pid {grandchild.pid}", flush=True)
time.sleep(600)
"""


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                    # a zombie of ours is not alive
        done, _ = os.waitpid(pid, os.WNOHANG)
        return done == 0
    except ChildProcessError:
        return True


def wait_gone(pid: int) -> bool:
    for _ in range(400):                    # the condition, not a duration, ends the wait
        if not alive(pid):
            return True
        time.sleep(0.05)
    return False


@pytest.fixture
def supervisor():
    sup = Supervisor()
    yield sup
    sup.cleanup()


@pytest.mark.parametrize("mode", ["obey", "ignore"])
def test_stop_ends_the_child_and_its_process_group(supervisor, tmp_path, mode):
    child = supervisor.start([sys.executable, "-c", CHILD, mode], tmp_path / "child.log",
                             name="child", stdout=subprocess.PIPE)
    fields = child.ready_fields(30)
    assert fields["sim"] == 1234 and alive(fields["grandchild_pid"])
    assert child.name == "child" and child.poll() is None
    rc = child.stop(timeout_s=0.5)
    assert rc is not None and child.poll() is not None
    assert rc == (-9 if mode == "ignore" else -15)      # SIGTERM ignored: the group's SIGKILL
    assert wait_gone(fields["grandchild_pid"])          # its process group went with it


def test_cleanup_kills_adopted_pids(supervisor, tmp_path):
    child = supervisor.start([sys.executable, "-c", CHILD, "obey"], tmp_path / "child.log",
                             stdout=subprocess.PIPE)
    fields = child.ready_fields(30)
    supervisor.adopt_ready(fields)
    assert fields["grandchild_pid"] in supervisor.pids
    supervisor.cleanup()
    assert child.poll() is not None
    assert wait_gone(fields["grandchild_pid"])


def test_a_child_that_exits_without_ready_is_reported_with_its_log(supervisor, tmp_path):
    child = supervisor.start([sys.executable, "-c", "import sys; sys.exit('no ports today')"],
                             tmp_path / "bad.log", stdout=subprocess.PIPE)
    with pytest.raises(ReadyTimeout, match="before READY"):
        child.ready(30)
    assert child.stop() == 1
    assert "no ports today" in child.tail()
