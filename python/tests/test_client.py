"""The HTTP client against a real server, and checkpoints a real job wrote, in numpy."""

import json
import shutil

import numpy as np
import pytest

import aviary

TINY_ORCHARD = {
    "kind": "orchard-imitation",
    "seed": 3,
    "config": {
        "teacher": {"episodes": 8, "batch": 8},
        "segmenter": {"steps": 10},
        "student": {"steps": 20, "checkpoint_every": 10},
        "eval": {"head_on": 1, "hidden": 1, "no_fruit": 0, "per_occlusion_bin": 0, "batch": 2},
    },
}


@pytest.fixture(scope="module")
def client(server_url, server_token):
    return aviary.Client(server_url, server_token)


@pytest.fixture(scope="module")
def finished_job(client):
    job = client.submit(TINY_ORCHARD, job_id="py-tiny-orchard")
    # Idempotent: the same id and spec answer the same job.
    assert client.submit(TINY_ORCHARD, job_id="py-tiny-orchard")["id"] == job["id"]
    events = list(client.events(job["id"]))
    kinds = {e["type"] for e in events}
    assert {"state", "progress", "metric"} <= kinds, kinds
    ids = [e["id"] for e in events]
    assert ids == sorted(ids)
    # Resuming from an event id replays only what came after it.
    assert len(list(client.events(job["id"], last_event_id=ids[-3]))) == 2
    done = client.wait(job["id"])
    assert done["state"] == "succeeded", done
    return done


def test_a_job_runs_and_its_results_download(client, finished_job, scratch):
    jid = finished_job["id"]
    assert any(j["id"] == jid for j in client.jobs(state="succeeded"))
    assert "student" in client.logs(jid)
    checkpoints = client.checkpoints(jid)
    names = [c["name"] for c in checkpoints]
    assert any(n.startswith("student-") for n in names), names
    path = client.download_checkpoint(jid, name=next(n for n in names if n.startswith("student-")),
                                      out=scratch)
    ckpt = aviary.load_checkpoint(path)
    assert ckpt.architecture == "resnet8"
    assert ckpt.step in (10, 20)
    listed = next(c for c in checkpoints if c["name"] == path.name)
    assert listed["step"] == ckpt.step
    # The weights are the server's: the file's checksum matches the listing, and the tensors
    # have the network's layouts.
    import hashlib
    assert hashlib.sha256((path / "model.safetensors").read_bytes()).hexdigest() == listed["sha256"]
    convs = [t for n, t in ckpt.tensors.items() if n.endswith(".weight") and t.ndim == 4]
    assert convs and all(t.dtype == np.float32 and np.all(np.isfinite(t)) for t in convs)
    assert sum(t.size for t in ckpt.tensors.values()) > 10_000
    episodes = client.episodes(jid)
    assert episodes
    log = client.download_episode(jid, episodes[0]["n"], out=scratch)
    assert log.read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_load_checkpoint_finds_the_newest_and_refuses_corruption(client, finished_job, scratch):
    jid = finished_job["id"]
    stage = scratch / "student"
    for c in client.checkpoints(jid):
        if c["name"].startswith("student-"):
            p = client.download_checkpoint(jid, name=c["name"], out=scratch)
            shutil.move(str(p), stage / p.name.removeprefix("student-"))
    newest = aviary.load_checkpoint(stage)
    assert newest.step == 20
    with pytest.raises(ValueError, match="several stages"):
        aviary.load_checkpoint(scratch)
    bad = scratch / "bad"
    shutil.copytree(newest.path, bad)
    raw = bytearray((bad / "model.safetensors").read_bytes())
    raw[-1] ^= 0xFF
    (bad / "model.safetensors").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="checksum"):
        aviary.load_checkpoint(bad)
    with pytest.raises(FileNotFoundError):
        aviary.load_checkpoint(scratch / "nowhere")


def test_errors_name_the_field_and_cancel_works(client, repo):
    with pytest.raises(aviary.AviaryError) as e:
        client.submit({"kind": "rollout", "rollout": {"episodes": 0}})
    assert e.value.status == 422 and e.value.field == "rollout.episodes"
    spec = json.loads((repo / "examples/jobs/rollout.json").read_text())
    spec["rollout"]["episodes"] = 400
    job = client.submit(spec, job_id="py-cancel")
    client.cancel(job["id"])
    assert client.wait(job["id"])["state"] == "cancelled"
    client.delete(job["id"])
    with pytest.raises(aviary.AviaryError) as e:
        client.job(job["id"])
    assert e.value.status == 404
