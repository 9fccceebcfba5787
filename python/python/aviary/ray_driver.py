"""The driver of an aviary job that runs on a Ray cluster.

An aviary server started with ``--ray-address`` submits a job with ``"executor": "ray"`` as a
Ray job whose entrypoint is::

    python -m aviary.ray_driver --server http://AVIARY:8080 --job JOB_ID

(the server's token arrives in ``AVIARY_TOKEN``). The driver reads the job's task from the
server, starts one learner actor (the whole orchard run, ``aviary._aviary.OrchardLearner``)
and N rollout actors (``aviary._aviary.OrchardRollout``), and moves the runtime's bytes
between them through Ray's object store: a publication of weights goes from the learner to
every rollout actor as one object, and each round's sample batch from a rollout actor straight
to the learner. The driver itself only sees version numbers. It reports the learner's events,
its checkpoint files and the final episodes back to the server, retrying while the server is
unreachable (a restarted server re-attaches to this Ray job and receives what was held back),
and stops when the server answers that the job is no longer running.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Any

#: Seconds between uploads of new checkpoint files.
FILE_SYNC_S = 5.0
#: Seconds a status round of the main loop waits for a rollout to finish.
WAIT_S = 0.5
#: Directories of the run that stay with the learner (the dataset is large and local).
LOCAL_ONLY = ("dataset",)


class JobGone(Exception):
    """The server answered 404 or 409: the job was cancelled, finished or deleted."""


class Reporter:
    """What the driver sends to the aviary server, each request retried until ``wait_s``."""

    def __init__(self, server: str, job: str, token: str | None, wait_s: float):
        self.base = server.rstrip("/") + "/v1/jobs/" + urllib.parse.quote(job)
        self.token = token
        self.wait_s = wait_s
        self.seq = 0

    def _send(self, method: str, path: str, body: bytes | None, ctype: str) -> bytes:
        headers = {"Content-Type": ctype}
        if self.token:
            headers["Authorization"] = f"Bearer {self.token}"
        deadline = time.monotonic() + self.wait_s
        delay = 0.5
        while True:
            req = urllib.request.Request(self.base + path, data=body, method=method, headers=headers)
            try:
                with urllib.request.urlopen(req, timeout=60) as r:
                    return r.read()
            except urllib.error.HTTPError as e:
                text = e.read().decode(errors="replace")
                if e.code in (404, 409):
                    raise JobGone(f"{method} {path}: HTTP {e.code}: {text}") from None
                if e.code < 500:
                    raise RuntimeError(f"{method} {path}: HTTP {e.code}: {text}") from None
                err = f"HTTP {e.code}: {text}"
            except (urllib.error.URLError, ConnectionError, TimeoutError, OSError) as e:
                err = str(e)
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"the aviary server was unreachable for {self.wait_s:.0f} s ({method} {path}: {err})"
                )
            time.sleep(delay)
            delay = min(delay * 2, 5.0)

    def task(self) -> dict[str, Any]:
        return json.loads(self._send("GET", "/remote/task", None, "application/json"))

    def events(self, events: list[dict[str, Any]]) -> None:
        if not events:
            return
        body = json.dumps({"seq": self.seq, "events": events}).encode()
        self._send("POST", "/remote/events", body, "application/json")
        self.seq += 1

    def log(self, line: str) -> None:
        self.events([{"type": "log", "line": line, "time": time.time()}])

    def file(self, rel: str, data: bytes) -> None:
        q = urllib.parse.urlencode({"path": rel})
        self._send("PUT", f"/remote/files?{q}", data, "application/octet-stream")

    def episode(self, n: int, record: dict[str, Any]) -> None:
        self._send("POST", f"/remote/episodes/{n}", json.dumps(record).encode(), "application/json")


class LearnerActor:
    """The learner: one orchard run in a background thread, its run directory local to the
    actor's node (uploaded file by file through :meth:`changed_files`)."""

    def __init__(self, config_json: str):
        from aviary import _aviary

        self.dir = Path(tempfile.mkdtemp(prefix="aviary-ray-learner-"))
        self.native = _aviary.OrchardLearner(config_json, str(self.dir))
        self.native.start()
        self.seen: dict[str, tuple[int, int]] = {}

    def status(self) -> dict[str, Any]:
        latest = None
        first = self.native.dagger_first_round()
        if first is not None:
            w = self.native.latest_weights(None)
            latest = None if w is None else w[0]
        return {
            "events": [json.loads(e) for e in self.native.poll()],
            "dagger_first_round": first,
            "weights_version": latest,
            "finished": self.native.finished(),
        }

    def latest_weights(self):
        return self.native.latest_weights(None)

    def send(self, batch) -> bool:
        return self.native.send(batch)

    def changed_files(self) -> list[tuple[str, bytes]]:
        """The run's files that are new or changed since the last call, as (path, bytes).

        The learner keeps writing while this walks: it removes old step checkpoints, so a
        directory or file can vanish between being listed and being read. ``os.walk`` skips a
        directory it can no longer open, and a file gone before it is read is left out (the
        next call sees the directory as it is then).
        """
        out = []
        for root, dirs, files in os.walk(self.dir):
            base = Path(root)
            top = base == self.dir
            dirs[:] = sorted(
                d for d in dirs if not d.startswith(".") and not (top and d in LOCAL_ONLY)
            )
            for name in sorted(files):
                p = base / name
                if name.startswith(".") or p.suffix == ".tmp":
                    continue
                rel = p.relative_to(self.dir)
                try:
                    st = p.stat()
                    key = (st.st_size, st.st_mtime_ns)
                    if self.seen.get(str(rel)) == key:
                        continue
                    data = p.read_bytes()
                except FileNotFoundError:
                    continue
                self.seen[str(rel)] = key
                out.append((rel.as_posix(), data))
        return out

    def outcome(self) -> str | None:
        return self.native.outcome()

    def cancel(self) -> None:
        self.native.cancel()


class RolloutActor:
    """One rollout worker: flies DAgger rounds with the weights it is handed."""

    def __init__(self, config_json: str):
        from aviary import _aviary

        self.native = _aviary.OrchardRollout(config_json)

    def fly(self, weights, round_: int):
        return self.native.fly(weights, round_)


def drive(task: dict[str, Any], reporter: Reporter) -> dict[str, Any]:
    """Runs the job on the cluster ``ray.init`` connected to; returns the learner's result."""
    import ray

    cfg = json.dumps(task["config"])
    n = int(task["rollout_actors"])
    cpus = float(task["actor_cpus"])
    learner = (
        ray.remote(LearnerActor).options(num_cpus=cpus, max_concurrency=n + 4).remote(cfg)
    )
    actors = [ray.remote(RolloutActor).options(num_cpus=cpus).remote(cfg) for _ in range(n)]
    reporter.log(f"ray: a learner actor and {n} rollout actor(s) of {cpus:g} CPU each")
    idle = list(range(n))
    inflight: dict[Any, int] = {}
    sends: list[Any] = []
    version = None
    weights_ref = None
    next_round = None
    last_sync = 0.0
    rounds = 0
    accepted = 0
    flown_by = [0] * n
    t0 = time.monotonic()
    try:
        while True:
            st = ray.get(learner.status.remote())
            reporter.events(st["events"])
            first = st["dagger_first_round"]
            if first is None:
                next_round = None
            else:
                if next_round is None:
                    next_round = first
                v = st["weights_version"]
                if v is not None and v != version:
                    version = v
                    # One object for every actor that flies this version.
                    weights_ref = learner.latest_weights.remote()
                while idle and weights_ref is not None:
                    a = idle.pop(0)
                    inflight[actors[a].fly.remote(weights_ref, next_round)] = a
                    next_round += 1
            if inflight:
                ready, _ = ray.wait(list(inflight), num_returns=len(inflight), timeout=WAIT_S)
                for ref in ready:
                    a = inflight.pop(ref)
                    idle.append(a)
                    flown_by[a] += 1
                    rounds += 1
                    # The batch goes from the rollout actor's store to the learner directly.
                    sends.append(learner.send.remote(ref))
            else:
                time.sleep(WAIT_S)
            if sends:
                done, sends = ray.wait(sends, num_returns=len(sends), timeout=0)
                # Raises a rollout's or the learner's error; False: DAgger had ended.
                accepted += sum(ray.get(done))
            if time.monotonic() - last_sync > FILE_SYNC_S or st["finished"]:
                last_sync = time.monotonic()
                for rel, data in ray.get(learner.changed_files.remote()):
                    reporter.file(rel, data)
            if st["finished"]:
                break
        accepted += sum(ray.get(sends))
        reporter.events(ray.get(learner.status.remote())["events"])
        wall = time.monotonic() - t0
        reporter.log(
            f"ray: {rounds} DAgger rounds flown by {n} rollout actor(s) "
            f"({', '.join(map(str, flown_by))}), {accepted} of them before the learner "
            f"finished, in {wall:.0f} s"
        )
        text = ray.get(learner.outcome.remote())
        return json.loads(text)
    except BaseException:
        # Stop the learner at a checkpoint; actors die with this driver.
        try:
            ray.get(learner.cancel.remote(), timeout=10)
        except Exception:
            pass
        raise


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m aviary.ray_driver", description=__doc__.split("\n")[0])
    p.add_argument("--server", required=True, help="the aviary server's URL")
    p.add_argument("--job", required=True, help="the aviary job id (also the Ray submission id)")
    p.add_argument(
        "--server-wait",
        type=float,
        default=float(os.environ.get("AVIARY_SERVER_WAIT_S", "600")),
        help="seconds to keep retrying while the server is unreachable",
    )
    a = p.parse_args(argv)
    reporter = Reporter(a.server, a.job, os.environ.get("AVIARY_TOKEN"), a.server_wait)
    try:
        task = reporter.task()
        if task["kind"] not in ("orchard-imitation", "orchard-dagger"):
            raise RuntimeError(f"the Ray driver runs orchard jobs, not {task['kind']}")
        import ray

        ray.init(logging_level="WARNING", log_to_driver=True)
        result = drive(task, reporter)
        for i, rec in enumerate(result["episodes"]):
            reporter.episode(i, rec)
        reporter.events([{"type": "result", "report": result["report"], "time": time.time()}])
        return 0
    except JobGone as e:
        print(f"aviary.ray_driver: the job is no longer running ({e}); stopping", file=sys.stderr)
        return 0
    except Exception as e:
        print(f"aviary.ray_driver: {e}", file=sys.stderr)
        try:
            reporter.log(f"ray driver failed: {e}")
        except Exception:
            pass
        return 1


if __name__ == "__main__":
    sys.exit(main())
