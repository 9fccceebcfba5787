"""Schemathesis hooks of aviary's API fuzz test (tests/tests/api_contract.rs).

JSON Schema states each field's own constraints, and the OpenAPI document states all of them
(types, ranges, lengths, enums, unknown fields). It cannot state constraints between fields:
an orchard config's image sizes must agree (the segmenter's input is the rendered frame, the
student's the frame pooled by `downsample`), bin ranges need max > min, and scenario weights
must not all be zero. The document describes these in words, and the server answers 422
naming the field.

So for `POST /v1/jobs` the built-in positive-data check is replaced by this one: a
schema-valid job spec must be accepted, except for a 422 that names one of those fields.
Anything else a valid spec gets back (a 422 for any other field, a 400) is a contract bug.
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
)

# What a valid submission may get besides success: wrong token, an id reused with another
# spec, a full queue.
ALLOWED = {401, 409, 429}


@schemathesis.check
def valid_job_specs_are_accepted(ctx, response, case):
    if case.operation.label != "POST /v1/jobs" or case.meta is None:
        return None
    if not case.meta.generation.mode.is_positive or response.status_code < 400:
        return None
    if response.status_code in ALLOWED:
        return None
    try:
        body = response.json()
    except ValueError:
        body = {}
    field = body.get("field") or ""
    if response.status_code == 422 and field.startswith(CROSS_FIELD):
        return None
    raise AssertionError(
        f"a schema-valid job spec was rejected with {response.status_code} "
        f"for field {field!r}: {body.get('message')}"
    )
