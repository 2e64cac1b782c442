"""Runs of the web app: one at a time, in a queue, each ``stressform run PROBLEM -o OUT`` in its own
process -- the very command line a user would type, so a problem set up in the app runs the same
from the shell, and a cancelled or crashed run ends with its process (its outputs are written
atomically, and a finished run's folder stays whatever becomes of the server).

A job's progress is the lines its process prints (stderr and stdout); ``JobQueue.events`` yields them (for
server-sent events) and then the final state: ``done`` (exit 0 or 4), ``failed`` (the error line
and its exit code, DESIGN.md's 1/2/3), or ``cancelled``.
"""

from __future__ import annotations

import asyncio
import itertools
import os
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

#: Exit codes of a run that wrote its outputs (4: the verdict failed under --strict).
DONE_CODES = (0, 4)


@dataclass
class Job:
    """One run: ``problem`` (a .toml in the workspace) into ``out``; ``lines`` its progress."""

    id: int
    problem: Path
    out: Path
    state: str = "queued"           # queued | running | done | failed | cancelled
    lines: list = field(default_factory=list)
    returncode: int | None = None
    process: subprocess.Popen | None = field(default=None, repr=False)

    def summary(self) -> dict:
        return {"id": self.id, "state": self.state, "returncode": self.returncode, "lines": len(self.lines),
                "problem": self.problem.name}


class JobQueue:
    """Jobs run one after another by a worker thread; ``submit``, ``cancel``, ``events``."""

    def __init__(self, python: str = sys.executable, env: dict | None = None):
        self.python = python
        self.env = env
        self.jobs: dict[int, Job] = {}
        self._ids = itertools.count(1)
        self._pending: list[Job] = []
        self._lock = threading.Condition()
        self._worker = threading.Thread(target=self._work, name="stressform-jobs", daemon=True)
        self._worker.start()

    def submit(self, problem: Path, out: Path) -> Job:
        with self._lock:
            job = Job(next(self._ids), problem, out)
            self.jobs[job.id] = job
            self._pending.append(job)
            self._lock.notify_all()
        return job

    def cancel(self, job_id: int) -> Job | None:
        with self._lock:
            job = self.jobs.get(job_id)
            if job is None:
                return None
            if job.state == "queued":
                self._pending.remove(job)
                job.state = "cancelled"
            elif job.state == "running":
                job.state = "cancelled"
                if job.process is not None:    # else _run sees the state when it has started it
                    job.process.terminate()    # the CLI's SIGTERM handler removes its temporary files
            self._lock.notify_all()
        return job

    def _work(self) -> None:
        while True:
            with self._lock:
                while not self._pending:
                    self._lock.wait()
                job = self._pending.pop(0)
                job.state = "running"
            self._run(job)

    def _run(self, job: Job) -> None:
        with self._lock:
            if job.state == "cancelled":       # cancelled between the queue and the start
                self._lock.notify_all()
                return
        cmd = [self.python, "-m", "stressform", "run", str(job.problem), "-o", str(job.out)]
        env = {**os.environ, **(self.env or {}), "PYTHONUNBUFFERED": "1"}
        try:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                    cwd=job.problem.parent, env=env, bufsize=1)
        except OSError as e:
            with self._lock:
                job.lines.append(f"error: could not start the run: {e}")
                job.state, job.returncode = "failed", 1
                self._lock.notify_all()
            return
        with self._lock:
            job.process = proc
            if job.state == "cancelled":
                proc.terminate()
        for line in proc.stdout:
            with self._lock:
                job.lines.append(line.rstrip("\n"))
                self._lock.notify_all()
        code = proc.wait()
        with self._lock:
            job.returncode = code
            if job.state != "cancelled":
                job.state = "done" if code in DONE_CODES else "failed"
            self._lock.notify_all()

    async def events(self, job_id: int):
        """``(kind, text)`` pairs of a job as they come: ``("line", ...)`` per progress line, then
        ``("state", done|failed|cancelled)``."""
        job = self.jobs[job_id]
        sent = 0
        while True:
            with self._lock:
                lines, state = job.lines[sent:], job.state
            for line in lines:
                yield "line", line
            sent += len(lines)
            if state in ("done", "failed", "cancelled") and sent >= len(job.lines):
                yield "state", state
                return
            await asyncio.sleep(0.2)
