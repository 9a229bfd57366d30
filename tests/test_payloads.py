"""Telemetry payloads: each builder produces exactly the fields the schema documents (the
service and the replay both publish through them), and never a NaN."""

import json
import math

import numpy as np
import pytest

from airship_fc.telemetry import payloads
from airship_fc.telemetry.schema import COMMON, FIELDS, validate

Y = np.array([1.0, 2.0, -3.0, 0.1, 0.2, 0.3])
X = np.array([10.0, 0.5, -0.5, 0.01, 0.02, 0.03])

BUILT = {
    "state": payloads.state(Y, X, "AIRSHIP_STATE"),
    "reference": payloads.reference(np.vstack([Y, X, 0 * X])),
    "errors": payloads.errors([1.0, -2.0, 0.5, 0.01, -0.02, 0.0], [5.0, 5.0, 5.0, 0.1, 0.1, 0.1], False),
    "observer": payloads.observer("paper", [1e3, 2e3, 3e3, 4e3, 5e3, 6e3]),
    "wrench": payloads.wrench(Y, 0x3F, ("fx",)),
    "status": payloads.status(mode="tracking", state_age_s=float("inf")),
    "events": payloads.event("mode_change", "standby -> tracking (command)"),
}


@pytest.mark.parametrize("topic", sorted(FIELDS))
def test_each_builder_gives_exactly_the_documented_fields(topic):
    p = payloads.envelope(topic, "1", 0, 7, 0.07, 1.7e9, BUILT[topic])
    assert set(p) == set(COMMON) | set(FIELDS[topic])
    validate(p)  # what a ground station can check a sample with
    json.dumps(p, allow_nan=False)  # strict JSON: no NaN or inf anywhere
    with pytest.raises(ValueError, match="missing"):
        validate({k: v for k, v in p.items() if k != "t_s"})


def test_the_errors_payload_is_consistent_in_its_units():
    e = BUILT["errors"]
    ne = [abs(a) / b for a, b in zip(e["position_error_ned_m"] + e["attitude_error_rad"],
                                     e["position_bound_m"] + e["attitude_bound_rad"])]
    assert e["normalized_error"] == ne and e["normalized_error_max"] == max(ne) == 0.4


def test_status_fills_unknown_fields_with_null_and_refuses_unknown_names():
    s = BUILT["status"]
    assert s["mode"] == "tracking" and s["law"] is None and s["state_age_s"] is None  # inf -> null
    replayed = payloads.status(mode="custom 4", replayed_from="x.tlog", note="not an airship")
    assert set(replayed) == set(FIELDS["status"]) | {"replayed_from", "note"}  # optional ones only when given
    with pytest.raises(TypeError, match="mde"):
        payloads.status(mde="tracking")


def test_finite_turns_non_finite_numbers_into_null():
    assert payloads.finite([1.0, math.nan, -math.inf, 2]) == [1.0, None, None, 2.0]
