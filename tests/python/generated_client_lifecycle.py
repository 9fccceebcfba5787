"""A whole job's lifecycle through a client generated from aviary's /openapi.json by
openapi-python-client (tests/tests/api_contract.rs generates it as `aviary_client`).

Every answer is parsed by the generated code into its generated model; a parse failure (a field
the document does not describe, a missing required one, a wrong type) raises and fails the
test. The generator has no notion of event streams, so the events route is read with the
generated client's own HTTP connection and each event is parsed with the generated
`ServerSentEvent` and event models.

usage: generated_client_lifecycle.py BASE_URL TOKEN
"""

import sys
import time

from aviary_client import AuthenticatedClient, Client
from aviary_client.api.jobs import (
    cancel, checkpoints, delete_job, episode_file, episodes, get_job, list_, logs, metric,
    submit,
)
from aviary_client.api.server import healthz
from aviary_client.models import (
    ApiError, EpisodeEvent, Job, JobList, LogEvent, MetricEvent, MetricHistory, MetricNames,
    ProgressEvent, ResultEvent, RolloutJobSpec, ServerSentEvent, StageEvent, StateEvent,
)
from generated_client_checks import check, read_events

EVENTS = {
    "state": StateEvent, "stage": StageEvent, "progress": ProgressEvent, "log": LogEvent,
    "metric": MetricEvent, "episode": EpisodeEvent, "result": ResultEvent,
}


def events(client, job_id):
    """The job's events, each through the generated models."""
    return read_events(client, f"/v1/jobs/{job_id}/events", ServerSentEvent, EVENTS)


def main():
    base, token = sys.argv[1], sys.argv[2]
    print("healthz:", healthz.sync(client=Client(base_url=base)))
    client = AuthenticatedClient(base_url=base, token=token, raise_on_unexpected_status=True)
    spec = RolloutJobSpec.from_dict({
        "kind": "rollout", "job_id": "generated-client-job", "seed": 11,
        "rollout": {"world": "arena-cage", "episodes": 2},
    })
    job = check("submit", submit.sync(client=client, body=spec), Job)
    assert isinstance(job.spec, RolloutJobSpec), job.spec
    check("resubmit (idempotent)", submit.sync(client=client, body=spec), Job)
    stream = events(client, job.id)
    kinds = sorted({type(e).__name__ for e in stream})
    print(f"events: {len(stream)} parsed ({', '.join(kinds)})")
    assert isinstance(stream[-1], StateEvent) and stream[-1].state.value == "succeeded", stream[-1]
    done = check("get", get_job.sync(job.id, client=client), Job)
    assert done.state.value == "succeeded", done.state
    listed = check("list", list_.sync(client=client, limit=10), JobList)
    assert any(j.id == job.id for j in listed.jobs)
    names = check("metric names", metric.sync(job.id, client=client), MetricNames)
    history = check("metric history",
                    metric.sync(job.id, client=client, name=names.names[0]), MetricHistory)
    assert history.points, history
    text = logs.sync(job.id, client=client)
    assert "state succeeded" in text, text
    print(f"logs: {len(text.splitlines())} lines")
    cks = checkpoints.sync(job.id, client=client)
    assert cks == [], cks
    print("checkpoints: [] (rollouts train nothing)")
    eps = episodes.sync(job.id, client=client)
    assert len(eps.episodes) == 2, eps
    print(f"episodes: {len(eps.episodes)}")
    body = episode_file.sync_detailed(job.id, 0, client=client)
    assert body.status_code == 200 and body.content[:8] == b"\x89MCAP0\r\n", body.content[:8]
    print(f"episode 0: {len(body.content)} bytes of MCAP")
    check("missing episode", episode_file.sync(job.id, 99, client=client), ApiError)
    check("cancel a finished job", cancel.sync(job.id, client=client), Job)
    # A second job, cancelled while queued or running, then deleted.
    other = RolloutJobSpec.from_dict({"kind": "rollout", "rollout": {"episodes": 50}})
    queued = check("submit another", submit.sync(client=client, body=other), Job)
    stopped = check("cancel it", cancel.sync(queued.id, client=client), Job)
    for _ in range(100):
        if stopped.state.value in ("cancelled", "succeeded", "failed"):
            break
        time.sleep(0.2)
        stopped = get_job.sync(queued.id, client=client)
    assert stopped.state.value == "cancelled", stopped.state
    for j in (job.id, queued.id):
        r = delete_job.sync_detailed(j, client=client)
        assert r.status_code == 204, r.status_code
    print("delete: 204, 204")
    check("get a deleted job", get_job.sync(job.id, client=client), ApiError)
    print("lifecycle: ok")


if __name__ == "__main__":
    main()
