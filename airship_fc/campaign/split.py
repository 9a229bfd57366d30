"""The cause split: a flight that left its bound schedule flown again with one cause taken
away at a time, so that its failure is attributed (docs/campaigns.md, "Cause split").

The variants of a scenario document (each the same draw, seed and law):

- ``exact_state``: no ``[sensors]`` and no ``[estimator]``: the controller sees the truth;
- ``no_turbulence``: no ``[wind.turbulence]`` (the mean wind, its shear and variation and the
  gusts stay);
- ``unlimited_actuators``: ``[actuators] enabled = false``: the law's wrench acts in full;
- ``exact_no_turbulence``: the first two together (the paper's world but for the wind and
  the actuators).

:func:`attribute` names the causes from which variants held: a single cause whose removal
alone makes the flight hold is *sufficient to remove* the failure — "estimation",
"turbulence", "authority" (several can be); if none alone does but exact state without
turbulence does, "estimation and turbulence together"; if nothing does, "none of these" (the
law or the reference itself: the mean wind, the mismatch, the gust).
"""

from __future__ import annotations

import copy

#: variant -> (what it takes away, as the report names it)
VARIANTS = {
    "exact_state": "estimation",
    "no_turbulence": "turbulence",
    "unlimited_actuators": "authority",
    "exact_no_turbulence": "estimation and turbulence together",
}
#: the separator of a split run's id: ``<run id>~<variant>``
SEP = "~"


def variant_document(doc: dict, variant: str) -> dict:
    """The scenario document ``doc`` with ``variant``'s cause taken away (module docstring)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r} (expected one of: {', '.join(VARIANTS)})")
    out = copy.deepcopy(doc)
    if variant in ("exact_state", "exact_no_turbulence"):
        out.pop("sensors", None)
        out.pop("estimator", None)
    if variant in ("no_turbulence", "exact_no_turbulence"):
        wind = out.get("wind")
        if isinstance(wind, dict):
            wind.pop("turbulence", None)
    if variant == "unlimited_actuators":
        act = out.get("actuators")
        if isinstance(act, dict):
            act.pop("fault", None)
            act["enabled"] = False
    name = out.setdefault("scenario", {}).get("name", "unnamed")
    out["scenario"]["name"] = f"{name}{SEP}{variant}"
    return out


def attribute(held: dict) -> str:
    """The cause(s) of a failure from ``held`` (variant -> whether that flight held the
    schedule; a variant missing or None was not flown or did not finish)."""
    single = [VARIANTS[v] for v in ("exact_state", "no_turbulence", "unlimited_actuators") if held.get(v)]
    if single:
        return " + ".join(single)
    if held.get("exact_no_turbulence"):
        return VARIANTS["exact_no_turbulence"]
    return "none of these"


def split_ids(run_id: str) -> list[str]:
    return [f"{run_id}{SEP}{v}" for v in VARIANTS]
