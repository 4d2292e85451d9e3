"""Pool workers die with a batch parent that is killed outright (SIGKILL, the OOM killer)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from handmodel.simulate import synth


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_workers_exit_when_the_parent_is_killed(tmp_path):
    spec = synth.GraspSpec(duration_s=1.5)
    for grasp, _ in synth.simulate_study(3, seed=3, spec=spec, calibration=False):
        synth.write_simulated(grasp, tmp_path / "trials" / f"{grasp.truth.subject}.trc")
    cmd = [sys.executable, "-m", "handmodel", "batch", str(tmp_path / "trials"), "--out",
           str(tmp_path / "out"), "--workers", "2", "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        parent = psutil.Process(proc.pid)
        deadline = time.monotonic() + 120
        workers: list[psutil.Process] = []
        while len(workers) < 2:  # the pool's workers (spawned interpreters), busy
            assert proc.poll() is None and time.monotonic() < deadline
            workers = [c for c in parent.children(recursive=True)
                       if "multiprocessing" in " ".join(c.cmdline())]  # fmt: skip
            time.sleep(0.1)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        _, alive = psutil.wait_procs(workers, timeout=20)
        assert not alive, [p.pid for p in alive]
    finally:
        for p in psutil.Process().children(recursive=True):
            if p.pid != os.getpid():
                p.kill()
