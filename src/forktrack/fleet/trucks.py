"""The trucks of a fleet scenario as single-truck scenarios (the simulator's public unit).

Truck i of ``fleet.trucks`` becomes the scenario with ``vehicle.start`` = its start pose,
``route`` = its route and ``sensors.uwb.tag_id`` = its tag id; everything else (building,
anchors, sensors, limits) is shared. Its streams are simulated by
:func:`forktrack.simulation.simulate_run` on its own time axis t_local ∈ [0, duration]; on the
fleet clock its transmissions happen at t_fleet = t_local + ``start_offset_s``.
"""

from __future__ import annotations

from ..errors import RouteError, ScenarioError
from ..scenario import LoadedScenario
from ..simulation import check_route_inside


def truck_scenario(loaded: LoadedScenario, index: int, *, uwb_rate_hz: float | None = None) -> LoadedScenario:
    """Truck ``index`` of the fleet as a LoadedScenario (UWB cycle rate optionally replaced)."""
    scn = loaded.scenario
    if scn.fleet is None:
        raise ScenarioError("the scenario has no 'fleet' section", file=loaded.path, field="fleet")
    truck = scn.fleet.trucks[index]
    uwb = scn.sensors.uwb.model_copy(
        update={"tag_id": truck.tag_id, **({"rate_hz": uwb_rate_hz} if uwb_rate_hz else {})}
    )
    sensors = scn.sensors.model_copy(update={"uwb": uwb})
    vehicle = scn.vehicle.model_copy(update={"start": truck.start})
    name = truck.name or f"truck-{index}"
    one = scn.model_copy(
        update={"name": f"{scn.name}/{name}", "vehicle": vehicle, "route": truck.route, "sensors": sensors,
                "fleet": None}
    )  # fmt: skip
    return LoadedScenario(scenario=one, path=loaded.path)


def check_fleet_routes(loaded: LoadedScenario) -> None:
    """Every truck's noise-free route stays in the building and off walls and racks; the error
    names the truck: ``fleet.trucks[3].route: drives through obstacles[12] ...``."""
    fleet = loaded.scenario.fleet
    if fleet is None:
        return
    xmin, ymin, xmax, ymax = loaded.scenario.building.bounds
    for i, truck in enumerate(fleet.trucks):
        s = truck.start
        if not (xmin < s.x < xmax and ymin < s.y < ymax):
            raise ScenarioError(
                f"start ({s.x}, {s.y}) is outside the building",
                file=loaded.path,
                field=f"fleet.trucks[{i}].start",
            )
        try:
            check_route_inside(truck_scenario(loaded, i))
        except RouteError as exc:
            raise RouteError(exc.reason, file=loaded.path, field=f"fleet.trucks[{i}].route") from None
