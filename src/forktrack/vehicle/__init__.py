"""The forklift: rate-limited unicycle kinematics, routes (DSL and command logs) and their replay
into the ground-truth stream (paper §4.1, §6.3)."""

from forktrack.vehicle.kinematics import (
    Actuation,
    CommandLog,
    Limits,
    Stepper,
    commands_at,
    simulate_truth,
    step_times,
)
from forktrack.vehicle.routes import (
    RouteStep,
    compile_route,
    parse_route,
    path_inside,
    read_command_log,
    route_duration,
    write_command_log,
)

__all__ = [
    "Actuation",
    "CommandLog",
    "Limits",
    "RouteStep",
    "Stepper",
    "commands_at",
    "compile_route",
    "parse_route",
    "path_inside",
    "read_command_log",
    "route_duration",
    "simulate_truth",
    "step_times",
    "write_command_log",
]
