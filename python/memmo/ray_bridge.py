"""Bridge worker of ``memmo build-library --ray`` (``python -m memmo.ray_bridge``).

The builder spawns it as it spawns ``memmo.worker`` and speaks the same protocol: the worker
configuration, then task lines on stdin, one frame per finished task on the original stdout.
The builder keeps its schedule, journal, shards, resume and merge; the bridge only forwards
each task to a Ray task that runs the worker's own per-task code (``_core._LibraryTask``, the
same ``worker_loop`` as ``memmo.worker``), so the rows are those of the process pool.

- ``MEMMO_RAY_ADDRESS``: the cluster to join; empty starts a local Ray instance, which stops
  with the bridge.
- ``MEMMO_RAY_MAX_TASKS``: most Ray tasks at once (``--workers``; a local instance's CPUs);
  empty: the cluster's CPUs, read again as nodes come and go. Tasks beyond it wait here in
  the builder's order, so a library decided early leaves little work behind.
- A Ray worker that dies (segfault, OOM kill) has its task retried, up to ``RETRIES`` times,
  on a Ray worker process of its own (``max_calls=1``): a worker that already planned a later
  task is past the retried task's slot of OMPL's seed sequence, and its row would depend on the
  schedule. When the retries run out the task is recorded failed (``error:worker_died:ray ...``).
- Exit code 3 (``FATAL``): the cluster cannot be joined; the builder stops without blaming a
  task. The builder gone (stdin closed with tasks outstanding, or a broken pipe): the bridge
  cancels its tasks and leaves.
- ``MEMMO_RAY_FAULT=crash:ID:MARKER`` (tests): the first attempt of task ID kills its Ray
  worker (and creates the file MARKER), so that the retry is what the library records.
"""

import collections
import logging
import os
import queue
import sys
import threading
import time

FATAL = 3
RETRIES = 3
_RUNNERS = {}


def _fault(task_id):
    spec = os.environ.get("MEMMO_RAY_FAULT", "")
    if not spec.startswith("crash:"):
        return
    _, tid, marker = spec.split(":", 2)
    if int(tid) == task_id and not os.path.exists(marker):
        with open(marker, "w") as f:
            f.write(f"{os.getpid()}\n")
        os._exit(1)  # as a segfault would: no exception reaches Ray, the worker is gone


def run_task(config, task_id, theta):
    """One task on a Ray worker: its frame (the planner is built once per worker process)."""
    _fault(task_id)
    runner = _RUNNERS.get(config)
    if runner is None:
        from . import _core

        runner = _RUNNERS[config] = _core._LibraryTask(config)
    return runner.run(task_id, theta)


def _parse_task(line):
    parts = line.split()
    if len(parts) not in (5, 7) or parts[0] != "task":  # target, then the task's pole if any
        raise ValueError(f"bad task line {line.strip()!r}")
    return int(parts[1]), [float(v) for v in parts[2:]]


def _write_all(fd, data):
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def _reader(stream, q):
    for line in stream:
        q.put(line)
    q.put(None)


class _Failed:
    """Frames of tasks whose Ray workers kept dying (the runner is built only when needed)."""

    def __init__(self, config):
        self.config = config
        self.runner = None

    def frame(self, task_id, theta, why):
        if self.runner is None:
            from . import _core

            self.runner = _core._LibraryTask(self.config)
        status = "error:worker_died:ray " + " ".join(why.split())[:200].replace("@", " ")
        return self.runner.failed(task_id, theta, status)


def _connect(address, max_tasks):
    import ray

    kw = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING, configure_logging=True)
    if address:
        ray.init(address=address, **kw)
    else:
        # a local instance: the builder's cores (or --workers), a small object store (a frame
        # is ~100 kB at most); it stops when this process ends
        ray.init(num_cpus=max_tasks or os.cpu_count() or 1, object_store_memory=256 << 20, **kw)
    return ray


def _cluster_cpus(ray):
    try:
        return max(1, int(ray.cluster_resources().get("CPU", 1)))
    except Exception:  # the GCS briefly unavailable: keep the last figure
        return None


def main():
    sys.stdout.flush()
    frames = os.dup(1)
    os.dup2(2, 1)  # Ray's and OMPL's prints must not corrupt the frame stream
    parent = os.getppid()
    stdin = sys.stdin
    config = stdin.readline()
    if not config.strip():
        return 0
    address = os.environ.get("MEMMO_RAY_ADDRESS", "").strip()
    max_tasks = int(os.environ.get("MEMMO_RAY_MAX_TASKS") or 0)
    try:
        ray = _connect(address, max_tasks)
    except Exception as exc:
        where = address or "a local instance"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"memmo ray bridge: cannot start Ray on {where}: {first}", file=sys.stderr)
        return FATAL
    # by reference (this file runs as __main__): the Ray workers import memmo.ray_bridge
    from memmo.ray_bridge import run_task as task

    remote = ray.remote(num_cpus=1, max_retries=0, retry_exceptions=False)(task)
    fresh = ray.remote(num_cpus=1, max_retries=0, retry_exceptions=False, max_calls=1)(task)
    tries = collections.Counter()  # id -> retries so far
    lines = queue.Queue()
    threading.Thread(target=_reader, args=(stdin, lines), daemon=True).start()
    waiting = collections.deque()  # (id, theta) in the builder's order
    running = {}  # ObjectRef -> (id, theta)
    failed = _Failed(config)
    cap, cap_at = max_tasks or _cluster_cpus(ray) or 1, time.monotonic()
    eof = False
    while True:
        # take what the builder sent; block only when there is nothing else to wait for
        try:
            block = not running and not eof
            while True:
                line = lines.get(block=block, timeout=0.5 if block else None)
                block = False
                if line is None:
                    eof = True
                    break
                if line.strip() == "exit":
                    eof = True
                    continue
                if line.strip():
                    waiting.append(_parse_task(line))
        except queue.Empty:
            pass
        if eof and (waiting or running):
            # the builder closes our stdin only with nothing outstanding: it is gone
            break
        if eof:
            return 0
        if os.getppid() != parent:
            break
        if not max_tasks and time.monotonic() - cap_at > 5.0:
            cap, cap_at = _cluster_cpus(ray) or cap, time.monotonic()
        while waiting and len(running) < cap:
            tid, theta = waiting.popleft()
            running[remote.remote(config, tid, theta)] = (tid, theta)
        if not running:
            continue
        done, _ = ray.wait(list(running), num_returns=1, timeout=0.2)
        for ref in done:
            tid, theta = running.pop(ref)
            try:
                frame = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:  # the task code raised: not retried
                frame = failed.frame(tid, theta, f"task raised {exc.cause!r}")
            except ray.exceptions.RayError as exc:  # its worker died
                if tries[tid] < RETRIES:
                    tries[tid] += 1
                    running[fresh.remote(config, tid, theta)] = (tid, theta)
                    continue
                frame = failed.frame(tid, theta, type(exc).__name__)
            try:
                _write_all(frames, frame)
            except BrokenPipeError:
                running[ref] = (tid, theta)
                eof = True
                break
        if eof:
            break
    for ref in running:
        ray.cancel(ref, force=True)
    return 0


if __name__ == "__main__":
    try:
        code = main()
    except KeyboardInterrupt:  # the run is being interrupted: not a failure of a task
        code = 130
    except BaseException as exc:
        print(f"memmo ray bridge: {exc!r}", file=sys.stderr)
        code = 1
    sys.stderr.flush()
    # no ray.shutdown(): a local instance is reaped with this process, a cluster drops the job
    os._exit(code)
