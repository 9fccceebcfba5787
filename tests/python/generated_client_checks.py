"""What the generated-client scripts share: checking that an answer parsed into the model the
document promises, and reading an event stream through the generated models (the generator
has no notion of event streams, so the route is read with the client's own HTTP connection)."""

import json


def check(what, answer, model):
    """The parsed answer must be an instance of the model the document promises."""
    if not isinstance(answer, model):
        raise SystemExit(f"{what}: expected {model.__name__}, got {answer!r}")
    print(f"{what}: {model.__name__}")
    return answer


def read_events(client, path, sse_model, models):
    """Reads the event stream at `path` to its end: each event through `sse_model`, its data
    through `models[data["type"]]`."""
    seen = []
    with client.get_httpx_client().stream("GET", path, timeout=120) as r:
        assert r.status_code == 200, r.status_code
        fields = {}
        for line in r.iter_lines():
            if line == "":
                if "data" in fields:
                    sse = sse_model.from_dict(fields)
                    data = json.loads(sse.data)
                    seen.append(models[data["type"]].from_dict(data))
                fields = {}
            elif not line.startswith(":") and ":" in line:
                k, _, v = line.partition(":")
                fields[k] = v.removeprefix(" ")
    return seen
