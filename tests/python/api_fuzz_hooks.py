"""Schemathesis hooks of aviary's API fuzz test (tests/tests/api_contract.rs).

JSON Schema states each field's own constraints, and the OpenAPI document states all of them
(types, ranges, lengths, enums, unknown fields). It cannot state constraints between fields:
an orchard config's image sizes must agree (the segmenter's input is the rendered frame, the
student's the frame pooled by `downsample`), bin ranges need max > min, and scenario weights
must not all be zero. The document describes these in words, and the server answers 422
naming the field.

So the built-in positive-data check is replaced by this one, equally strict everywhere: a
schema-valid request must be accepted (2xx, 3xx, or 401/403/404/409/429, as schemathesis
allows by default), and for `POST /v1/jobs` a 422 is accepted only when it names one of those
fields. Anything else a valid request gets back is a contract bug. (A per-operation override
would not reach the stateful phase, which checks submissions too.)
"""

import schemathesis

# Fields whose rules span several fields; a 422 naming one of them is documented behaviour.
CROSS_FIELD = (
    "config.downsample",
    "config.segmenter.model",
    "config.student.model",
    "config.student.bins",
    "config.teacher.scenarios",
    "config.dagger.scenarios",
    # pvn2-supervised: Stage 1's sizes must agree (LingUNet input = features + 3, its size =
    # ego_cells, a multiple of 2^levels, its text = embedding); frames must be multiples of
    # the feature net's 4; jobs refuse client paths (data.instructions).
    "config.stage1",
    "config.vision.intrinsics",
    "config.data.instructions",
    # few-shot PVN2: the grounding networks' frames must be the run's frames, and jobs refuse
    # client paths (few_shot.models).
    "config.few_shot",
    # few-shot PVN2 trains without SuReAL for now: `grounding: few-shot` with `method: sureal`
    # (pvn2-supervised) or in a pvn2-sureal job is refused naming the field.
    "config.method",
    "config.grounding",
    # grounding: the objectness segmenter reads RGB frames (3 input channels) whose sides are
    # multiples of 4 (the U-Net pools twice), the frames the AR data is rendered at.
    "config.train.segmenter.model",
    # PVN2 kinds: `start_from` names another job, which must exist, have succeeded and have a
    # config this one can continue (state no schema can state).
    "start_from",
    # `"executor": "ray"` runs orchard kinds only, on a server started with --ray-address
    # (this one has none); `ray` settings only go with it.
    "executor",
    "ray",
    # Ray jobs fly DAgger asynchronously and refuse an explicit `dagger.synchronous: true`.
    "config.dagger.synchronous",
    # pvn2-eval's instruction file: a layout's names must be catalogue landmarks, and its
    # positions and paths must lie inside the arena, whose size is the instruction's `world`'s.
    "config.instructions",
)

# POST /v1/objects: what an upload's parts contain (an image must decode as PNG or JPEG) and
# whether its phrases differ once trimmed and lower-cased are beyond a schema; the 422 names
# the part (`image[2]`, `phrase[3]`).
UPLOAD_CONTENT = ("image[", "phrase[")

# POST /v1/flights: the job must exist, be a PVN2 or orchard job and have succeeded (the fuzzed
# server has none, so every well-formed request ends here), a typed flight needs its
# instruction (not blank), a checkpoint must be one of the job's, PVN2 flies only the arena
# worlds, a start must be inside the arena and clear of its landmarks, and an orchard job's
# request names a scenario and seed and none of PVN2's fields (nor a PVN2 job's the orchard's):
# state no schema can state.
FLIGHT_FIELDS = (
    "job",
    "instruction",
    "instruction_from",
    "checkpoint",
    "world",
    "layout_seed",
    "start",
    "scenario",
    "seed",
)

# What a valid request may get besides success: wrong token, forbidden, no such resource, an
# id reused with another spec, a full queue (5xx is the not_a_server_error check's).
ALLOWED = {401, 403, 404, 409, 429}


@schemathesis.check
def valid_requests_are_accepted(ctx, response, case):
    if case.meta is None or not case.meta.generation.mode.is_positive:
        return None
    if response.status_code < 400 or response.status_code >= 500:
        return None
    if response.status_code in ALLOWED:
        return None
    try:
        body = response.json()
    except ValueError:
        body = {}
    field = body.get("field") or ""
    submission = case.operation.label == "POST /v1/jobs"
    if submission and response.status_code == 422 and field.startswith(CROSS_FIELD):
        return None
    flight = case.operation.label == "POST /v1/flights"
    if flight and response.status_code == 422 and field.startswith(FLIGHT_FIELDS):
        return None
    upload = case.operation.label == "POST /v1/objects"
    if upload and response.status_code == 422 and field.startswith(UPLOAD_CONTENT):
        return None
    raise AssertionError(
        f"a schema-valid request was rejected with {response.status_code} "
        f"for field {field!r}: {body.get('message')}"
    )
