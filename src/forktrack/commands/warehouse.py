"""``forktrack scenario warehouse``: write a generated racked warehouse as a scenario file.

The file is validated with the ordinary loader (routes checked against walls and racks) before it
is written, atomically; a parameter that cannot work (racks that do not fit the hall) raises a
:class:`~forktrack.errors.ScenarioError` naming the command-line option.
"""

from __future__ import annotations

from pathlib import Path

import yaml
from pydantic import ValidationError

from ..buildings.warehouse import WarehouseSpec
from ..buildings.warehouse_scenario import WarehouseAnchors, WarehouseFleet, warehouse_scenario
from ..errors import ForktrackError, ScenarioError
from ..io.atomic import atomic_write_text
from ..scenario import LoadedScenario, parse_scenario
from ..simulation import check_route_inside

#: model field → command-line option (the error names what the user typed)
OPTION_OF = {
    "placement": "--anchors",
    "spacing_m": "--anchor-spacing",
    "grid": "--anchor-grid",
    "height_m": "--height",
    "trucks": "--trucks",
    "kind": "--route-kind",
    "seed": "--seed",
}


def option_name(field: str) -> str:
    return OPTION_OF.get(field) or "--" + field.removesuffix("_m").replace("_", "-")


def _model(cls, values: dict, prefix: str = ""):
    try:
        return cls(**{k: v for k, v in values.items() if v is not None})
    except ValidationError as exc:
        err = exc.errors()[0]
        field = str(err["loc"][0]) if err["loc"] else ""
        opt = "--anchor-height" if prefix == "anchor" and field == "height_m" else option_name(field)
        raise ForktrackError(err["msg"].removeprefix("Value error, "), field=opt) from None


def write_warehouse(out: Path, spec_values: dict, anchor_values: dict, fleet_values: dict, *,
                    max_range_m: float, name: str) -> dict:  # fmt: skip
    """Generate, validate and write the scenario; returns a summary (faces, anchors, trucks)."""
    spec = _model(WarehouseSpec, spec_values)
    anchors = _model(WarehouseAnchors, anchor_values, "anchor")
    fleet = _model(WarehouseFleet, fleet_values)
    if anchors.height_m >= spec.height_m:
        raise ForktrackError(f"{anchors.height_m:g} m is not below the roof ({spec.height_m:g} m)",
                             field="--anchor-height")  # fmt: skip
    if not max_range_m > 0:
        raise ForktrackError(f"must be > 0, got {max_range_m}", field="--max-range")
    try:
        data, layout = warehouse_scenario(spec, anchors, fleet, max_range_m=max_range_m, name=name)
    except ScenarioError as exc:
        raise ScenarioError(exc.reason, field=option_name(exc.field or "")) from None
    scn = parse_scenario(data, out)
    loaded = LoadedScenario(scenario=scn, path=out)
    check_route_inside(loaded)
    from ..fleet.trucks import check_fleet_routes

    check_fleet_routes(loaded)
    header = f"# {data['description']}\n# written by `forktrack scenario warehouse`; docs/warehouse.md\n"
    atomic_write_text(out, header + yaml.safe_dump(data, sort_keys=False, width=200, default_flow_style=None))
    return {
        "file": str(out),
        "faces": layout.face_count,
        "racks": len(layout.racks),
        "anchors": len(scn.anchors),
        "trucks": len(scn.fleet.trucks) if scn.fleet else 0,
        "aisles": len(layout.aisle_y),
        "aisle_width_m": spec.aisle_m,
    }
