"""A live flight's lifecycle through the client generated from aviary's /openapi.json
(tests/tests/flights.rs generates it as `aviary_client` against a server with a trained PVN2
job): the layout, a refused request, a flight started, its event stream parsed with the
generated `FlightServerSentEvent` and event models, the finished flight and its summary, the
list, the MCAP log, and DELETE of a finished flight.

usage: generated_client_flight.py BASE_URL TOKEN JOB
"""

import sys

from aviary_client import AuthenticatedClient
from aviary_client.api.flights import get_flight, layout, list_, log, start, stop
from aviary_client.models import (
    ApiError, Flight, FlightDecisionEvent, FlightErrorEvent, FlightRequest,
    FlightServerSentEvent, FlightSummaryEvent, Layout,
)
from aviary_client.models.layout_world import LayoutWorld
from generated_client_checks import check, read_events

EVENTS = {"decision": FlightDecisionEvent, "summary": FlightSummaryEvent, "error": FlightErrorEvent}


def events(client, flight_id):
    """The flight's events, each through the generated models."""
    return read_events(client, f"/v1/flights/{flight_id}/events", FlightServerSentEvent, EVENTS)


def main():
    base, token, job = sys.argv[1], sys.argv[2], sys.argv[3]
    client = AuthenticatedClient(base_url=base, token=token, raise_on_unexpected_status=True)
    shown = check("layout", layout.sync(client=client, world=LayoutWorld.ARENA_CAGE, seed=4), Layout)
    assert shown.landmarks and shown.generated_instruction, shown
    bad = FlightRequest.from_dict({"job": job, "instruction": ""})
    check("an empty instruction", start.sync(client=client, body=bad), ApiError)
    body = FlightRequest.from_dict(
        {"job": job, "layout_seed": 4, "instruction_from": "generated", "speed": "max"})
    flight = check("start", start.sync(client=client, body=body), Flight)
    stream = events(client, flight.id)
    kinds = [type(e).__name__ for e in stream]
    print(f"events: {len(stream)} parsed ({kinds.count('FlightDecisionEvent')} decisions)")
    assert isinstance(stream[-1], FlightSummaryEvent), stream[-1]
    assert kinds.count("FlightDecisionEvent") == stream[-1].summary.decisions
    done = check("get", get_flight.sync(flight.id, client=client), Flight)
    assert done.state.value == "finished" and done.summary.emd_m is not None, done
    listed = list_.sync(client=client)
    assert any(isinstance(f, Flight) and f.id == flight.id for f in listed), listed
    print("list: [Flight]")
    mcap = log.sync_detailed(flight.id, client=client)
    assert mcap.status_code == 200 and mcap.content[:8] == b"\x89MCAP0\r\n", mcap.content[:8]
    print(f"log: {len(mcap.content)} bytes of MCAP")
    check("delete a finished flight", stop.sync(flight.id, client=client), Flight)
    check("a missing flight", get_flight.sync("flight-999999", client=client), ApiError)
    print("flight lifecycle: ok")


if __name__ == "__main__":
    main()
