"""Scenario files: the schema (pydantic v2 models) and loading with one-line errors.

This is the one place for the rules of user input. A scenario is a YAML file with the top-level
keys ``name``, ``description``, ``building``, ``anchors``, ``vehicle``, ``sensors``, ``route``,
``campaign``, ``simulation``, ``survey``, ``scene``, ``fleet``, ``channel_access`` and ``locator``
(docs/scenario.md documents every key with units and defaults; docs/locator-config.md the
``locator`` keys). Units are SI; angles in files are degrees where the key says ``_deg``.

Every mistake — unknown key, wrong type, negative thickness, duplicate anchor id, anchor outside
the building, a route that leaves the building, an unreadable file — is raised as a
:class:`~forktrack.errors.ScenarioError` whose message is ``<file>: <field path>: <reason>``.
"""

from __future__ import annotations

import math
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from .anchor_ids import canonical_id, natural_sorted
from .errors import ScenarioError
from .locator_config import LocatorFieldError, LocatorSection
from .yaml_input import format_loc, read_yaml

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Point2 = tuple[Finite, Finite]
LinkLabel = Literal["los", "nlos_soft", "nlos_hard", "out"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ----------------------------------------------------------------------------------------- building
class Wall(_Model):
    """A wall: the centre segment ``start``→``end`` [m] extruded ±thickness/2, from the floor up."""

    start: Point2
    end: Point2
    thickness_m: Positive = 0.2
    height_m: Positive = 3.0

    @model_validator(mode="after")
    def _non_degenerate(self) -> Wall:
        if math.dist(self.start, self.end) <= 1e-9:
            raise ValueError("wall start and end coincide (zero-length wall)")
        return self


class Obstacle(_Model):
    """A box obstacle (rack, machine, stacked pallets): centre [m], size [m], yaw [deg], height [m]."""

    name: str = ""
    center: Point2
    size: tuple[Positive, Positive]
    yaw_deg: Finite = 0.0
    height_m: Positive = 2.0


class Building(_Model):
    walls: list[Wall] = Field(min_length=1)
    obstacles: list[Obstacle] = []

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) [m] of the wall centre lines: the building's extent."""
        xs = [p[0] for w in self.walls for p in (w.start, w.end)]
        ys = [p[1] for w in self.walls for p in (w.start, w.end)]
        return min(xs), min(ys), max(xs), max(ys)


def _anchor_id(value: object) -> str:
    if isinstance(value, list | dict | None):
        raise ValueError("an anchor id is a number or a string")
    return canonical_id(value)


#: an anchor id: an integer or a string in the YAML, kept as its canonical string (forktrack.anchor_ids)
AnchorId = Annotated[str, BeforeValidator(_anchor_id)]


class Anchor(_Model):
    """A UWB anchor: id (an integer or a string, :mod:`forktrack.anchor_ids`) and world position [m]."""

    id: AnchorId
    x: Finite
    y: Finite
    z: Finite


# ------------------------------------------------------------------------------------------ vehicle
class Pose2(_Model):
    x: Finite
    y: Finite
    yaw_deg: Finite = 0.0


class VehicleLimits(_Model):
    max_speed_mps: Positive = 2.0
    max_accel_mps2: Positive = 1.0
    max_yaw_rate_radps: Positive = 1.0
    max_yaw_accel_radps2: Positive = 2.0


class Vehicle(_Model):
    """The forklift: start pose, sensor placement (body frame: x forward, y left) and limits."""

    start: Pose2
    tag_lever_arm_m: Point2 = (0.0, 0.0)
    tag_height_m: Positive = 1.5
    flow_lever_arm_m: Point2 = (0.0, 1.0)
    flow_height_m: Positive = 0.5
    imu_lever_arm_m: Point2 = (0.0, 0.0)
    footprint_radius_m: NonNegative = 0.5
    limits: VehicleLimits = VehicleLimits()


# ------------------------------------------------------------------------------------------ sensors
class UwbSensor(_Model):
    rate_hz: Positive = 10.0
    tag_id: Annotated[int, Field(ge=0, le=32767)] = 0
    profile: str = "gtec-2020"
    nlos_soft_max_thickness_m: Positive = 0.25
    max_range_m: Positive | None = None
    #: ``simultaneous``: every anchor ranged at the cycle stamp (the paper's plugin);
    #: ``round_robin``: one anchor per slot, anchor j of a cycle at t_cycle + j·slot_s (real TWR tags)
    schedule: Literal["simultaneous", "round_robin"] = "simultaneous"
    #: round-robin slot [s], a multiple of the simulation step; default 1 / (rate_hz · M) rounded
    #: down to a whole number of steps
    slot_s: Positive | None = None

    def slot_steps(self, step_hz: float, n_anchors: int) -> int:
        """Simulation steps per round-robin slot (0 for the simultaneous schedule)."""
        if self.schedule == "simultaneous":
            return 0
        if self.slot_s is None:
            return max(math.floor(step_hz / (self.rate_hz * max(n_anchors, 1)) + 1e-9), 1)
        return round(self.slot_s * step_hz)


class ImuSensor(_Model):
    """Gazebo's IMU noise model with the paper's parameters (§6.2.2) as defaults."""

    rate_hz: Positive = 100.0
    accel_noise_mean_mps2: Finite = 0.0
    accel_noise_sigma_mps2: NonNegative = 1.7e-2
    accel_bias_mean_mps2: Finite = 0.1
    accel_bias_sigma_mps2: NonNegative = 0.01
    gyro_noise_mean_radps: Finite = 0.0
    gyro_noise_sigma_radps: NonNegative = 2e-4
    gyro_bias_mean_radps: Finite = 7.5e-6
    gyro_bias_sigma_radps: NonNegative = 8e-7
    #: Gazebo's dynamic bias (first-order Gauss-Markov): driving σ_b [unit/√s] and correlation
    #: time τ [s]. Not in the paper (Gazebo's default is off); defaults are a consumer MEMS's.
    accel_dynamic_bias_sigma_mps2_rts: NonNegative = 1e-3
    accel_dynamic_bias_tau_s: Positive = 1000.0
    gyro_dynamic_bias_sigma_radps_rts: NonNegative = 1e-5
    gyro_dynamic_bias_tau_s: Positive = 1000.0
    #: per-run yaw alignment offset σ [rad] of the IMU's attitude output (it integrates the gyro)
    yaw_offset_sigma_rad: NonNegative = 0.0175
    #: white noise σ [rad] on the IMU's yaw output (Gazebo adds none)
    yaw_noise_sigma_rad: NonNegative = 0.0
    gravity_mps2: Positive = 9.8


class FloorZone(_Model):
    """An axis-aligned floor patch [m] whose texture gives the flow camera this quality (0–255)."""

    x_min: Finite
    y_min: Finite
    x_max: Finite
    y_max: Finite
    quality: Annotated[int, Field(ge=0, le=255)]

    @model_validator(mode="after")
    def _ordered(self) -> FloorZone:
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise ValueError("zone needs x_max > x_min and y_max > y_min")
        return self


class FlowSensor(_Model):
    """PX4Flow-style optical flow (noise on the integrated angular flow, quality by floor zone)."""

    rate_hz: Positive = 20.0
    noise_sigma_rad: NonNegative = 1e-3
    distance_noise_sigma_m: NonNegative = 0.002
    floor_quality: Annotated[int, Field(ge=0, le=255)] = 200
    fail_below_quality: Annotated[int, Field(ge=0, le=255)] = 50
    zones: list[FloorZone] = []
    quality_sigma: NonNegative = 10.0  #: per-frame jitter σ of the reported quality
    outlier_below_quality: Annotated[int, Field(ge=0, le=255)] = 100
    outlier_probability: Annotated[float, Field(ge=0, le=1)] = 0.3  #: p_out at the failure threshold
    outlier_sigma_mps: NonNegative = 0.5  #: σ of an outlier frame's velocity error per axis
    message_loss_probability: Annotated[float, Field(ge=0, le=1)] = 0.01
    failed_message: Literal["zero", "none"] = "zero"  #: failed frames: quality-0 message or none


class OdomSensor(_Model):
    """Wheel odometry / truck speed (sensors/odom.py has the model): scale error, white noise,
    slip while spinning. Defaults: a CAN-bus speed good to ~2 cm/s, 1 % wheel-size spread."""

    rate_hz: Positive = 50.0
    speed_scale_error: Annotated[float, Field(gt=-0.5, lt=0.5)] = 0.0
    speed_scale_sigma: NonNegative = 0.01
    speed_noise_sigma_mps: NonNegative = 0.02
    yaw_rate_noise_sigma_radps: NonNegative = 0.005
    slip_min_yaw_rate_radps: Positive = 0.3
    slip_speed_sigma_mps: NonNegative = 0.05
    slip_yaw_fraction: Annotated[float, Field(ge=0.0, le=1.0)] = 0.05


class Sensors(_Model):
    uwb: UwbSensor = UwbSensor()
    imu: ImuSensor = ImuSensor()
    flow: FlowSensor = FlowSensor()
    odom: OdomSensor = OdomSensor()


# -------------------------------------------------------------------------------------------- scene
class SceneOptions(_Model):
    """Which indirect paths the link tracer searches when the direct path is blocked
    (docs/channel-paths.md). The defaults are the paper's model: one specular bounce."""

    max_bounces: Literal[1, 2] = 1
    diffraction: bool = False
    frequency_ghz: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 6.4896
    relative_permittivity: Annotated[float, Field(ge=1, le=100, allow_inf_nan=False)] = 5.24
    path_rule: Literal["strongest", "first"] = "strongest"
    #: NLOS-hard links losing more than this [dB] are timed through the walls (None: off;
    #: `channel fit --through-wall` learns it: extras.nlos_hard_geometry.through_wall.threshold_db)
    through_wall_db: NonNegative | None = None
    #: which kernel traces (same results): by scene size, brute force, or the grid (paper model only)
    tracer: Literal["auto", "brute_force", "grid"] = "auto"

    @model_validator(mode="after")
    def _grid_supports_the_paper_model(self) -> SceneOptions:
        if self.tracer == "grid" and (self.max_bounces != 1 or self.diffraction):
            raise ValueError("tracer 'grid' supports max_bounces: 1 without diffraction only (use auto)")
        return self

    def trace_kwargs(self) -> dict:
        """Keyword arguments of :func:`forktrack.scene.trace_links` for these options."""
        return {
            "max_bounces": self.max_bounces,
            "diffraction": self.diffraction,
            "frequency_hz": self.frequency_ghz * 1e9,
            "permittivity": self.relative_permittivity,
            "path_rule": self.path_rule,
            "tracer": self.tracer,
            **({} if self.through_wall_db is None else {"through_wall_db": self.through_wall_db}),
        }


# -------------------------------------------------------------------------------- route, campaign
class Actuation(_Model):
    """Per-replay actuation noise (Monte Carlo replays differ as Gazebo's physics does)."""

    speed_scale_sigma: NonNegative = 0.01
    yaw_rate_scale_sigma: NonNegative = 0.01
    speed_noise_sigma_mps: NonNegative = 0.01
    yaw_rate_noise_sigma_radps: NonNegative = 0.01


class Route(_Model):
    """Either ``commands`` (route DSL lines, docs/routes.md) or ``log`` (a teleop command-log CSV,
    path relative to the scenario file)."""

    commands: list[str] | None = None
    log: str | None = None
    command_hz: Positive = 10.0
    actuation: Actuation = Actuation()

    @model_validator(mode="after")
    def _one_source(self) -> Route:
        if (self.commands is None) == (self.log is None):
            raise ValueError("give exactly one of 'commands' or 'log'")
        if self.commands is not None and not self.commands:
            raise ValueError("'commands' is empty")
        return self


class Campaign(_Model):
    runs: Annotated[int, Field(ge=1)] = 100
    configs: list[str] = ["uwb", "uwb+imu", "uwb+imu+flow"]
    seed: Annotated[int, Field(ge=0)] = 2019


class Simulation(_Model):
    step_hz: Annotated[float, Field(ge=100, allow_inf_nan=False)] = 200.0


class SurveyPoint(_Model):
    """A static tag position of a measurement campaign with the link class expected to each anchor."""

    x: Finite
    y: Finite
    z: Finite | None = None
    expected: dict[AnchorId, LinkLabel] = {}


# ------------------------------------------------------------------ fleet, channel access (issue 13)
class FleetTruck(_Model):
    """One forklift of a fleet: its tag id, start pose, route and start offset [s] on the fleet
    clock (its tag is on from the offset to the end of its route)."""

    name: str = ""
    tag_id: Annotated[int, Field(ge=0, le=32767)]
    start: Pose2
    route: Route
    start_offset_s: NonNegative = 0.0


class Fleet(_Model):
    trucks: list[FleetTruck] = Field(min_length=1)

    @field_validator("trucks")
    @classmethod
    def _unique_tags(cls, trucks: list[FleetTruck]) -> list[FleetTruck]:
        seen: set[int] = set()
        for t in trucks:
            if t.tag_id in seen:
                raise ValueError(f"duplicate tag_id {t.tag_id}")
            seen.add(t.tag_id)
        return trucks


class Phy(_Model):
    """DW1000 PHY settings that set a frame's air time (forktrack.fleet.channel_access)."""

    data_rate_kbps: Literal[110, 850, 6800] = 6800
    prf_mhz: Literal[16, 64] = 64
    preamble_symbols: Literal[64, 128, 256, 512, 1024, 1536, 2048, 4096] = 128
    payload_bytes: Annotated[int, Field(ge=1, le=1023)] = 12


class Tdma(_Model):
    """PANS-like TDMA: 100 ms superframe of 15 slots (15 tags at 10 Hz)."""

    superframe_ms: Positive = 100.0
    slots: Annotated[int, Field(ge=1)] = 15
    slot_ms: Positive = 5.0
    rate_per_tag_hz: Positive = 10.0
    anchors_per_slot: Annotated[int, Field(ge=1)] = 4
    overflow: Literal["slow", "starve"] = "slow"


class Aloha(_Model):
    """Unsynchronised transmissions (pure ALOHA), e.g. TDoA blinks; optional capture [dB]."""

    rate_per_tag_hz: Positive = 10.0
    frames_per_update: Annotated[int, Field(ge=1)] = 1
    capture_db: NonNegative | None = None


class ChannelAccess(_Model):
    mode: Literal["none", "tdma", "aloha"] = "none"
    phy: Phy = Phy()
    tdma: Tdma = Tdma()
    aloha: Aloha = Aloha()

    def frame_airtime_s(self) -> float:
        from .fleet.channel_access import frame_airtime_s

        p = self.phy
        return frame_airtime_s(p.data_rate_kbps, p.prf_mhz, p.preamble_symbols, p.payload_bytes)

    def check(self, step_hz: float) -> None:
        """Cross-field rules of the active ``mode`` (raise _FieldError): slots fit the superframe, a
        slot holds the ranging exchange ((anchors + 2) frames), rates fit the superframe and the
        step grid. :func:`check_channel_access` applies them to another mode of the same file."""
        from .fleet.channel_access import superframes_per_update

        if self.mode == "aloha":
            _divides(step_hz, self.aloha.rate_per_tag_hz, "channel_access.aloha.rate_per_tag_hz")
        if self.mode != "tdma":
            return
        t, pre = self.tdma, "channel_access.tdma"
        if t.slots * t.slot_ms > t.superframe_ms + 1e-9:
            raise _FieldError(
                f"{pre}.slots",
                f"{t.slots} slots of {t.slot_ms:g} ms need {t.slots * t.slot_ms:g} ms; the superframe "
                f"holds {t.superframe_ms:g} ms",
            )
        exchange_ms = (t.anchors_per_slot + 2) * self.frame_airtime_s() * 1e3
        if t.slot_ms < exchange_ms:
            raise _FieldError(
                f"{pre}.slot_ms",
                f"{t.slot_ms:g} ms is shorter than a ranging exchange with {t.anchors_per_slot} anchors "
                f"({exchange_ms:.3f} ms of air time)",
            )
        try:
            superframes_per_update(t.rate_per_tag_hz, t.superframe_ms / 1e3)
        except ValueError as exc:
            raise _FieldError(f"{pre}.rate_per_tag_hz", str(exc)) from None
        _divides(step_hz, 1e3 / t.superframe_ms, f"{pre}.superframe_ms")


def _divides(step_hz: float, hz: float, field: str) -> None:
    ratio = step_hz / hz
    if hz > step_hz or abs(ratio - round(ratio)) > 1e-9:
        raise _FieldError(field, f"rate {hz:g} Hz must divide the simulation step rate {step_hz} Hz")


def check_channel_access(loaded: LoadedScenario, mode: str) -> ChannelAccess:
    """The scenario's channel access switched to ``mode``, checked (ScenarioError naming the field)."""
    ca = loaded.scenario.channel_access.model_copy(update={"mode": mode})
    try:
        ca.check(loaded.scenario.simulation.step_hz)
    except _FieldError as exc:
        raise ScenarioError(exc.reason, file=loaded.path, field=exc.field) from None
    return ca


class Scenario(_Model):
    name: str = Field(min_length=1)
    description: str = ""
    building: Building
    anchors: list[Anchor] = Field(min_length=1)
    vehicle: Vehicle
    sensors: Sensors = Sensors()
    route: Route
    campaign: Campaign = Campaign()
    simulation: Simulation = Simulation()
    survey: list[SurveyPoint] = []
    scene: SceneOptions = SceneOptions()
    fleet: Fleet | None = None
    channel_access: ChannelAccess = ChannelAccess()
    #: the locator's parameters (docs/locator-config.md); None: defaults + the vehicle geometry
    locator: LocatorSection | None = None

    @field_validator("anchors")
    @classmethod
    def _unique_ids(cls, anchors: list[Anchor]) -> list[Anchor]:
        seen: set[int] = set()
        for a in anchors:
            if a.id in seen:
                raise ValueError(f"duplicate anchor id {a.id}")
            seen.add(a.id)
        return anchors

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        xmin, ymin, xmax, ymax = self.building.bounds
        tol = 1e-9
        for i, a in enumerate(self.anchors):
            if not (xmin - tol <= a.x <= xmax + tol and ymin - tol <= a.y <= ymax + tol):
                raise _FieldError(
                    f"anchors[{i}]",
                    f"anchor {a.id} at ({a.x}, {a.y}) is outside the building "
                    f"[{xmin}, {xmax}] x [{ymin}, {ymax}] m",
                )
        s = self.vehicle.start
        if not (xmin < s.x < xmax and ymin < s.y < ymax):
            raise _FieldError("vehicle.start", f"start ({s.x}, {s.y}) is outside the building")
        step = self.simulation.step_hz
        for name in ("uwb", "imu", "flow", "odom"):
            rate = getattr(self.sensors, name).rate_hz
            ratio = step / rate
            if rate > step or abs(ratio - round(ratio)) > 1e-9:
                raise _FieldError(
                    f"sensors.{name}.rate_hz",
                    f"{rate} Hz must divide the simulation step rate {step} Hz",
                )
        self._check_slots(step)
        unknown = {aid for p in self.survey for aid in p.expected} - {a.id for a in self.anchors}
        if unknown:
            raise _FieldError("survey", f"unknown anchor id(s) {natural_sorted(unknown)}")
        self.channel_access.check(step)
        return self

    def _check_slots(self, step_hz: float) -> None:
        uwb = self.sensors.uwb
        if uwb.schedule != "round_robin":
            return
        if uwb.slot_s is not None and abs(uwb.slot_s * step_hz - round(uwb.slot_s * step_hz)) > 1e-6:
            raise _FieldError(
                "sensors.uwb.slot_s", f"{uwb.slot_s} s is not a multiple of the step 1/{step_hz} s"
            )
        k, m = uwb.slot_steps(step_hz, len(self.anchors)), len(self.anchors)
        if k * m / step_hz > 1.0 / uwb.rate_hz + 1e-9:
            raise _FieldError(
                "sensors.uwb.slot_s",
                f"{m} anchors × {k / step_hz} s slots exceed the {1.0 / uwb.rate_hz} s cycle of rate_hz",
            )

    def anchor_ids(self) -> list[str]:
        return [a.id for a in self.anchors]


class _FieldError(ValueError):
    """A cross-field check that knows the field path it concerns."""

    def __init__(self, field: str, reason: str):
        super().__init__(reason)
        self.field = field
        self.reason = reason


# -------------------------------------------------------------------------------------- loading
def _validation_error(exc: ValidationError, path: Path) -> ScenarioError:
    err = exc.errors()[0]
    ctx_err = (err.get("ctx") or {}).get("error")
    if isinstance(ctx_err, _FieldError):
        return ScenarioError(ctx_err.reason, file=path, field=ctx_err.field)
    if isinstance(ctx_err, LocatorFieldError):  # a LocatorConfig check: path inside `locator:`
        field = f"{format_loc(tuple(err['loc']))}.{ctx_err.field}"
        return ScenarioError(ctx_err.reason, file=path, field=field)
    loc = format_loc(tuple(err["loc"]))
    kind = err["type"]
    if kind == "extra_forbidden":
        reason = "unknown key"
    elif kind == "missing":
        reason = "required key is missing"
    else:
        reason = err["msg"].removeprefix("Value error, ")
        if "input" in err and kind not in ("value_error",) and not isinstance(err["input"], dict | list):
            reason += f" (got {err['input']!r})"
    more = len(exc.errors()) - 1
    if more:
        reason += f" (and {more} more problem{'s' if more > 1 else ''})"
    return ScenarioError(reason, file=path, field=loc)


BUILTIN_PACKAGE = "forktrack.scenarios"


def builtin_scenario_names() -> list[str]:
    """Names of the scenarios shipped inside the package (``forktrack scenarios``)."""
    root = resources.files(BUILTIN_PACKAGE)
    return sorted(p.name.removesuffix(".yaml") for p in root.iterdir() if p.name.endswith(".yaml"))


def scenario_path(name_or_path: str | Path) -> Path:
    """A scenario argument → file path: an existing file, else a built-in name."""
    p = Path(name_or_path)
    if p.exists():
        return p
    names = builtin_scenario_names()
    if str(name_or_path) in names:
        return Path(str(resources.files(BUILTIN_PACKAGE) / f"{name_or_path}.yaml"))
    if p.suffix in (".yaml", ".yml") or p.parent != Path("."):
        raise ScenarioError("no such file", file=p)
    raise ScenarioError(
        f"unknown scenario {str(name_or_path)!r}: not a file and not a built-in ({', '.join(names)})"
    )


def parse_scenario(data: object, path: Path) -> Scenario:
    """Validate already-parsed YAML data (``path`` is only used in messages)."""
    if not isinstance(data, dict):
        raise ScenarioError("the file must hold a mapping of scenario keys", file=path)
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise _validation_error(exc, path) from None


def load_scenario(name_or_path: str | Path, *, check_route: bool = True) -> LoadedScenario:
    """Read, validate and (by default) check that the route stays inside the building."""
    path = scenario_path(name_or_path)
    scn = parse_scenario(read_yaml(path), path)
    loaded = LoadedScenario(scenario=scn, path=path)
    if check_route:
        from .simulation import check_route_inside

        check_route_inside(loaded)
        if scn.fleet is not None:
            from .fleet.trucks import check_fleet_routes

            check_fleet_routes(loaded)
    return loaded


class LoadedScenario(BaseModel):
    """A validated scenario and the file it came from (relative route logs resolve against it)."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    scenario: Scenario
    path: Path

    @property
    def name(self) -> str:
        return self.scenario.name

    def resolve(self, relative: str) -> Path:
        p = Path(relative)
        return p if p.is_absolute() else self.path.parent / p
