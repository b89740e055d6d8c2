"""The one registry of measurement models and sensors.

A model's code is its index here (built-ins: :class:`ObsKind`); the compiled step reaches model
code c through :func:`model_table` — numba first-class function pointers plus the models' state
columns and angle components as arrays — so registering a model never requires recompiling or
editing the step. A sensor (configuration token → model + stream preparation) is found by name.

Adding a sensor: write its model module (evaluate + MeasurementModel), then
``register_sensor(Sensor(name, model, prepare, consts, stream))`` — see docs/extending.md.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import typed

from forktrack.estimation.models.base import MAX_ANGLES, MODEL_FN_TYPE, MeasurementModel, Sensor
from forktrack.estimation.motion import MAX_STATE

#: what the compiled kernels receive: per model code its function, compact H columns, angles
ModelTable = namedtuple("ModelTable", "fns cols ncols angles nangles")

_models: list[MeasurementModel] = []
_sensors: dict[str, Sensor] = {}
_table: list = [None]


def register_model(model: MeasurementModel) -> int:
    """Add a model (idempotent for the same object); returns its code."""
    for code, m in enumerate(_models):
        if m is model:
            return code
        if m.name == model.name:
            raise ValueError(f"a different model named {model.name!r} is already registered")
    _models.append(model)
    _table[0] = None
    return len(_models) - 1


def register_sensor(sensor: Sensor) -> int:
    """Add a sensor (configuration token) and its model; returns the model's code."""
    if "+" in sensor.name or not sensor.name:
        raise ValueError(f"sensor name must be a non-empty token without '+', got {sensor.name!r}")
    old = _sensors.get(sensor.name)
    if old is not None and old != sensor:
        raise ValueError(f"a different sensor named {sensor.name!r} is already registered")
    code = register_model(sensor.model)
    _sensors[sensor.name] = sensor
    return code


def model_code(model: MeasurementModel | str) -> int:
    for code, m in enumerate(_models):
        if m is model or m.name == model:
            return code
    raise KeyError(f"model {model!r} is not registered")


def model(code: int) -> MeasurementModel:
    return _models[code]


def sensor(name: str) -> Sensor:
    return _sensors[name]


def sensor_names() -> tuple[str, ...]:
    return tuple(_sensors)


def model_table() -> ModelTable:
    """The registry as kernel input (rebuilt after a registration)."""
    if _table[0] is None:
        fns = typed.List.empty_list(MODEL_FN_TYPE)
        n = len(_models)
        cols = np.zeros((n, MAX_STATE), np.int64)
        ncols = np.zeros(n, np.int64)
        angles = np.full((n, MAX_ANGLES), -1, np.int64)
        nangles = np.zeros(n, np.int64)
        for c, m in enumerate(_models):
            fns.append(m.evaluate)
            cols[c, : len(m.cols)] = m.cols
            ncols[c] = len(m.cols)
            angles[c, : len(m.angles)] = m.angles
            nangles[c] = len(m.angles)
        _table[0] = ModelTable(fns, cols, ncols, angles, nangles)
    return _table[0]


def max_aux_width() -> int:
    return max((m.aux_width for m in _models), default=1)
