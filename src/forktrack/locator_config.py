"""The locator's configuration as data: a validated ``locator:`` mapping (scenario section or
``--locator-config FILE``) → :class:`~forktrack.estimation.LocatorConfig` (docs/locator-config.md).

The schema is not written twice: :func:`section_model` derives a pydantic model from the
dataclass itself — one key per dataclass field, its type (floats finite), its default, nested
dataclasses (``robust:`` → :class:`~forktrack.estimation.robust.RobustConfig`) as nested mappings
— with ``extra="forbid"``, so a field added to ``LocatorConfig`` is a key at once and a misspelt
key is an error. The dataclass's own ``__post_init__`` checks (σ > 0, …) run during validation,
and every mistake reads ``<file>: locator.<field path>: <reason>``.

Only the keys a file *sets* count (``model_fields_set``): they are laid over a base configuration,
so a file that sets ``range_sigma_m`` does not reset the tag height taken from a scenario or a run.
Precedence, lowest first: the dataclass defaults; the vehicle geometry (a scenario's ``vehicle:``
section, or a run's meta.json); the ``locator:`` keys; command-line geometry options.

Vehicle geometry → locator fields (:data:`VEHICLE_TO_LOCATOR`; a target the dataclass does not
have is not carried): ``tag_height_m`` → ``tag_z_m`` [m]; ``flow_lever_arm_m``, ``tag_lever_arm_m``,
``imu_lever_arm_m`` → the fields of the same name (body frame x forward, y left [m]), which the
flow, range and IMU models use (estimation/models/).
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator

from forktrack.errors import ConfigError, ForktrackError
from forktrack.estimation import LocatorConfig
from forktrack.estimation.config import generic_device_config
from forktrack.yaml_input import format_loc, read_yaml

Finite = Annotated[float, Field(allow_inf_nan=False)]
#: scenario ``vehicle:`` key → LocatorConfig field (carried when the dataclass has the field)
VEHICLE_TO_LOCATOR = {
    "tag_height_m": "tag_z_m",
    "flow_lever_arm_m": "flow_lever_arm_m",
    "tag_lever_arm_m": "tag_lever_arm_m",
    "imu_lever_arm_m": "imu_lever_arm_m",
}
SECTION = "locator"


class LocatorFieldError(ValueError):
    """A dataclass check that failed, with the field path inside the ``locator:`` mapping."""

    def __init__(self, field: str, reason: str):
        super().__init__(reason)
        self.field = field
        self.reason = reason


def _finite(hint: Any) -> Any:
    """``float`` → finite float, also inside tuples; other types unchanged."""
    if hint is float:
        return Finite
    if typing.get_origin(hint) is tuple:
        return tuple[tuple(_finite(a) for a in typing.get_args(hint))]  # type: ignore[misc]
    return hint


@functools.cache
def section_model(cls: type) -> type[BaseModel]:
    """A pydantic model (extra keys forbidden) with one optional key per field of dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            fields[f.name] = (section_model(hint), Field(default_factory=section_model(hint)))
        else:
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            fields[f.name] = (_finite(hint), default)
    checks = model_validator(mode="after")(_check_builds)
    validators = {"_dataclass_checks": checks} if cls is LocatorConfig else {}
    return create_model(
        f"{cls.__name__}Section",
        __config__=ConfigDict(extra="forbid", frozen=True),
        __validators__=validators,
        **fields,
    )


def _check_builds(section: BaseModel) -> BaseModel:
    apply_section(LocatorConfig(), section)
    return section


#: the validated ``locator:`` mapping (pydantic model derived from LocatorConfig)
LocatorSection = section_model(LocatorConfig)


def explicit_values(section: BaseModel) -> dict[str, Any]:
    """The keys a mapping set (nested mappings as dicts of their set keys)."""
    out = {}
    for name in section.model_fields_set:
        value = getattr(section, name)
        out[name] = explicit_values(value) if isinstance(value, BaseModel) else value
    return out


def _replace(base: Any, changes: dict[str, Any], prefix: str) -> Any:
    """``dataclasses.replace`` recursively; a failed dataclass check names its full field path."""
    kwargs = {}
    for name, value in changes.items():
        current = getattr(base, name)
        if dataclasses.is_dataclass(current) and isinstance(value, dict):
            kwargs[name] = _replace(current, value, f"{prefix}{name}.")
        else:
            kwargs[name] = tuple(value) if isinstance(current, tuple) else value
    try:
        return dataclasses.replace(base, **kwargs)
    except ForktrackError as exc:
        field = f"{prefix}{exc.field}" if exc.field else prefix.rstrip(".")
        raise LocatorFieldError(field, exc.reason) from None


def apply_section(base: LocatorConfig, section: BaseModel | None) -> LocatorConfig:
    """``base`` with the keys ``section`` set laid over it (None: ``base`` unchanged)."""
    return base if section is None else _replace(base, explicit_values(section), "")


def defaults_for_log(meta: dict) -> LocatorConfig:
    """The lowest level of a ``locate`` / ``ros-node`` configuration (docs/locator-config.md): the
    simulated devices' shipped defaults for a forktrack simulation (``meta`` of format
    forktrack-run), the generic device levels
    (:func:`~forktrack.estimation.config.generic_device_config`) for any other log."""
    from forktrack.io.run_dir import RUN_FORMAT

    return LocatorConfig() if meta.get("format") == RUN_FORMAT else generic_device_config()


def with_geometry(base: LocatorConfig, geometry: dict[str, Any]) -> LocatorConfig:
    """``base`` with the locator fields of ``geometry`` (field name → value) that the dataclass has."""
    names = {f.name for f in dataclasses.fields(LocatorConfig)}
    return _replace(base, {k: v for k, v in geometry.items() if k in names}, "")


def vehicle_geometry(vehicle: Any) -> dict[str, Any]:
    """A scenario's vehicle section as locator fields (:data:`VEHICLE_TO_LOCATOR`)."""
    return {target: getattr(vehicle, key) for key, target in VEHICLE_TO_LOCATOR.items()}


def locator_config_for(scn: Any, base: LocatorConfig | None = None) -> LocatorConfig:
    """The one adapter from a scenario to the locator: defaults (or ``base``), then the vehicle's
    geometry, then the scenario's ``locator:`` keys."""
    cfg = with_geometry(base or LocatorConfig(), vehicle_geometry(scn.vehicle))
    return apply_section(cfg, getattr(scn, "locator", None))


def validation_problem(exc: ValidationError) -> tuple[str, str]:
    """(field path, reason) of the first problem of a pydantic error inside a locator mapping."""
    err = exc.errors()[0]
    ctx_err = (err.get("ctx") or {}).get("error")
    if isinstance(ctx_err, LocatorFieldError):
        return ctx_err.field, ctx_err.reason
    kind = err["type"]
    reason = {"extra_forbidden": "unknown key", "missing": "required key is missing"}.get(kind)
    if kind == "missing" and err["loc"] and isinstance(err["loc"][-1], int):
        reason = "too few values"
    if reason is None:
        reason = err["msg"].removeprefix("Value error, ")
        if "input" in err and not isinstance(err["input"], dict | list):
            reason += f" (got {err['input']!r})"
    return format_loc(tuple(err["loc"])), reason


def parse_section(data: Any, path: Path | str) -> BaseModel:
    """Validate a ``locator:`` mapping; mistakes raise ConfigError ``path: locator.<field>: reason``."""
    if not isinstance(data, dict):
        raise ConfigError("the locator configuration must be a mapping of keys", file=path, field=SECTION)
    try:
        return LocatorSection.model_validate(data)
    except ValidationError as exc:
        field, reason = validation_problem(exc)
        raise ConfigError(reason, file=path, field=f"{SECTION}.{field}") from None


def load_locator_file(path: str | Path) -> BaseModel:
    """A ``--locator-config`` YAML file: the keys at the top level, or under one ``locator:`` key
    (so a scenario-style snippet works too)."""
    path = Path(path)
    data = read_yaml(path, ConfigError)
    if isinstance(data, dict) and set(data) == {SECTION}:
        data = data[SECTION]
    return parse_section({} if data is None else data, path)


def config_dict(cfg: LocatorConfig) -> dict[str, Any]:
    """The effective configuration as JSON-ready data (tuples as lists), as written into results."""

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return list(v) if isinstance(v, tuple) else v

    return plain(dataclasses.asdict(cfg))
