"""A small client for an aviary server's HTTP API (``/v1``), so notebooks need no curl.

    client = aviary.Client("http://127.0.0.1:8080")     # token from AVIARY_TOKEN or ./aviary-data/token
    job = client.submit("examples/jobs/smoke.json")
    for event in client.events(job["id"]):
        print(event)
    path = client.download_checkpoint(job["id"], out="checkpoints")
    ckpt = aviary.load_checkpoint(path)

Only the standard library is used. Errors the server answers (4xx/5xx with
``{"error", "field", "message"}``) raise :class:`AviaryError`.
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

#: Job states after which nothing changes.
FINAL_STATES = frozenset({"succeeded", "failed", "cancelled"})


class AviaryError(Exception):
    """An error answer of the server: HTTP ``status``, the ``error`` code, the ``field`` it
    names (a dotted path such as ``config.student.batch``, or ``None``) and the ``message``."""

    def __init__(self, status: int, error: str, field: str | None, message: str):
        where = f" ({field})" if field else ""
        super().__init__(f"HTTP {status} {error}{where}: {message}")
        self.status = status
        self.error = error
        self.field = field
        self.message = message


def _token(token: str | None, data_dir: str | Path) -> str | None:
    if token:
        return token
    if os.environ.get("AVIARY_TOKEN"):
        return os.environ["AVIARY_TOKEN"]
    f = Path(data_dir) / "token"
    return f.read_text().strip() if f.is_file() else None


class Client:
    """The API of the aviary server at ``url``."""

    def __init__(
        self,
        url: str = "http://127.0.0.1:8080",
        token: str | None = None,
        *,
        data_dir: str | Path = "aviary-data",
        timeout: float = 30.0,
    ):
        """``token``: the bearer token (default ``AVIARY_TOKEN``, then ``<data_dir>/token``).
        ``timeout``: seconds for each request (event streams wait as long as the job runs)."""
        self.url = url.rstrip("/")
        self.token = _token(token, data_dir)
        self.timeout = timeout

    def _open(
        self,
        method: str,
        path: str,
        *,
        body: Any = None,
        query: dict[str, Any] | None = None,
        headers: dict[str, str] | None = None,
        timeout: float | None = None,
    ):
        q = {k: v for k, v in (query or {}).items() if v is not None}
        url = self.url + "/v1" + path + ("?" + urllib.parse.urlencode(q) if q else "")
        h = dict(headers or {})
        if self.token:
            h["Authorization"] = f"Bearer {self.token}"
        data = None
        if body is not None:
            data = json.dumps(body).encode()
            h["Content-Type"] = "application/json"
        req = urllib.request.Request(url, data=data, method=method, headers=h)
        try:
            return urllib.request.urlopen(req, timeout=timeout or self.timeout)
        except urllib.error.HTTPError as e:
            raw = e.read()
            try:
                err = json.loads(raw)
                raise AviaryError(
                    e.code, err.get("error", "error"), err.get("field"), err.get("message", "")
                ) from None
            except (ValueError, AttributeError):
                raise AviaryError(e.code, "error", None, raw.decode(errors="replace")) from None

    def _json(self, method: str, path: str, **kw: Any) -> Any:
        with self._open(method, path, **kw) as r:
            return json.loads(r.read())

    def submit(
        self,
        spec: dict[str, Any] | str | Path,
        *,
        job_id: str | None = None,
        seed: int | None = None,
    ) -> dict[str, Any]:
        """Submits a job spec (a dict, or the path of a JSON file such as
        ``examples/jobs/smoke.json``); ``job_id`` makes retries idempotent. Returns the job."""
        if not isinstance(spec, dict):
            spec = json.loads(Path(spec).read_text())
        spec = dict(spec)
        if job_id is not None:
            spec["job_id"] = job_id
        if seed is not None:
            spec["seed"] = seed
        return self._json("POST", "/jobs", body=spec)

    def job(self, job_id: str) -> dict[str, Any]:
        """One job (state, progress, result, ...)."""
        return self._json("GET", f"/jobs/{urllib.parse.quote(job_id)}")

    def jobs(self, state: str | None = None, offset: int = 0, limit: int = 50) -> list[dict]:
        """Jobs, newest first."""
        return self._json(
            "GET", "/jobs", query={"state": state, "offset": offset, "limit": limit}
        )["jobs"]

    def cancel(self, job_id: str) -> dict[str, Any]:
        """Cancels a job (it stops at its next step, after a checkpoint)."""
        return self._json("POST", f"/jobs/{urllib.parse.quote(job_id)}/cancel")

    def delete(self, job_id: str) -> None:
        """Deletes a finished job and its files."""
        self._open("DELETE", f"/jobs/{urllib.parse.quote(job_id)}").close()

    def events(self, job_id: str, last_event_id: int | None = None) -> Iterator[dict[str, Any]]:
        """The job's events (``state``, ``stage``, ``progress``, ``log``, ``metric``,
        ``episode``, ``result``) as they happen, from after ``last_event_id``; ends when the
        job ends. Each event dict gains ``"id"``, its event id, for resuming."""
        headers = {"Accept": "text/event-stream"}
        if last_event_id is not None:
            headers["Last-Event-ID"] = str(last_event_id)
        with self._open(
            "GET", f"/jobs/{urllib.parse.quote(job_id)}/events", headers=headers, timeout=3600
        ) as r:
            event_id, data = None, []
            for raw in r:
                line = raw.decode().rstrip("\r\n")
                if not line:
                    if data:
                        event = json.loads("\n".join(data))
                        if event_id is not None and isinstance(event, dict):
                            event["id"] = int(event_id) if event_id.isdigit() else event_id
                        yield event
                    event_id, data = None, []
                elif line.startswith("data:"):
                    data.append(line[5:].lstrip(" "))
                elif line.startswith("id:"):
                    event_id = line[3:].strip()

    def wait(self, job_id: str) -> dict[str, Any]:
        """Follows the job's events until it ends; returns the finished job."""
        for _ in self.events(job_id):
            pass
        job = self.job(job_id)
        if job.get("state") not in FINAL_STATES:
            raise AviaryError(0, "stream_ended", None, f"job {job_id} is still {job.get('state')}")
        return job

    def metrics(self, job_id: str, name: str) -> list[dict[str, float]]:
        """One metric's history: ``[{"step", "value", "time"}, ...]``."""
        return self._json(
            "GET", f"/jobs/{urllib.parse.quote(job_id)}/metrics", query={"name": name}
        )["points"]

    def logs(self, job_id: str) -> str:
        """The job's text log."""
        with self._open("GET", f"/jobs/{urllib.parse.quote(job_id)}/logs") as r:
            return r.read().decode()

    def checkpoints(self, job_id: str) -> list[dict[str, Any]]:
        """The job's checkpoints (name, step, size, sha256, created, files)."""
        return self._json("GET", f"/jobs/{urllib.parse.quote(job_id)}/checkpoints")

    def _download(self, path: str, out: Path, query: dict[str, Any] | None = None) -> Path:
        out.parent.mkdir(parents=True, exist_ok=True)
        part = out.with_name(out.name + ".part")
        with self._open("GET", path, query=query, timeout=600) as r, open(part, "wb") as f:
            while chunk := r.read(1 << 20):
                f.write(chunk)
        part.replace(out)
        return out

    def download_checkpoint(
        self, job_id: str, name: str | None = None, out: str | Path = "."
    ) -> Path:
        """Downloads every file of checkpoint ``name`` (default: the newest) into
        ``out/<name>/`` and returns that directory (ready for :func:`aviary.load_checkpoint`)."""
        listed = self.checkpoints(job_id)
        if not listed:
            raise AviaryError(404, "not_found", None, f"job {job_id} has no checkpoints yet")
        if name is None:
            info = max(listed, key=lambda c: (c["created"], c["step"]))
        else:
            match = [c for c in listed if c["name"] == name]
            if not match:
                names = ", ".join(c["name"] for c in listed)
                raise AviaryError(404, "not_found", "name", f"no checkpoint {name!r} ({names})")
            info = match[0]
        target = Path(out) / info["name"]
        for file in info["files"]:
            self._download(
                f"/jobs/{urllib.parse.quote(job_id)}/checkpoints/{urllib.parse.quote(info['name'])}",
                target / file,
                {"file": file},
            )
        return target

    def episodes(self, job_id: str) -> list[dict[str, Any]]:
        """The job's episode logs (``n``, ``file``, ``bytes``)."""
        return self._json("GET", f"/jobs/{urllib.parse.quote(job_id)}/episodes")["episodes"]

    def download_episode(self, job_id: str, n: int, out: str | Path = ".") -> Path:
        """Downloads episode log ``n`` (MCAP) into ``out`` and returns the file."""
        target = Path(out) / f"{int(n):06}.mcap"
        return self._download(f"/jobs/{urllib.parse.quote(job_id)}/episodes/{int(n)}", target)
