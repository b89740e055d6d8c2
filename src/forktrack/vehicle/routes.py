"""Routes: a small text DSL compiled to command logs, and command-log CSV I/O.

A route is what the paper's operator drove with the joystick (§6.3): a sequence of velocity
commands, recorded as a log and replayed many times. Here a route is either such a log (CSV,
:func:`read_command_log`) or a DSL text compiled to the same 10 Hz form (:func:`compile_route`),
so both go through one replay path (:func:`forktrack.vehicle.kinematics.simulate_truth`).

DSL (one command per line, ``#`` starts a comment, blank lines ignored; docs/routes.md)::

    move V OMEGA DURATION        # v [m/s] (<0 reverse), ω [rad/s] (curve radius V/OMEGA), for DURATION [s]
    spin ANGLE_DEG [RATE_DEGPS]  # turn in place by ANGLE [°] (CCW +) at RATE [°/s] (default 30)
    moveto X Y [SPEED] [reverse] # stop, face (or back towards) the world point, drive there, stop
    stop DURATION                # v = ω = 0 for DURATION [s]
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forktrack.errors import RouteError
from forktrack.geometry import wrap_angles
from forktrack.io.atomic import atomic_write_text
from forktrack.streams import Truth
from forktrack.vehicle.kinematics import TIME_EPS_S, CommandLog, Limits, Stepper

DEFAULT_SPIN_RATE_DEGPS = 30.0
DEFAULT_MOVETO_SPEED_MPS = 1.0
#: moveto: drive phase ends when the remaining along-track distance is below this [m].
MOVETO_STOP_TOL_M = 0.01
#: moveto: the target must be reached within this after the vehicle has stopped [m].
MOVETO_REACH_TOL_M = 0.05
#: moveto: fraction of max_accel used by the stopping profile v = sqrt(2·f·a_max·d).
MOVETO_DECEL_FRACTION = 0.5
#: moveto: heading gain [1/s] (ω* = k·heading error) and the distance [m] below which it is off.
MOVETO_HEADING_GAIN = 1.0
MOVETO_HEADING_OFF_M = 0.25
_ARGS = {"move": (3, 3), "spin": (1, 2), "moveto": (2, 4), "stop": (1, 1)}
_USAGE = {
    "move": "move V OMEGA DURATION",
    "spin": "spin ANGLE_DEG [RATE_DEGPS]",
    "moveto": "moveto X Y [SPEED] [reverse]",
    "stop": "stop DURATION",
}
COLUMNS = ("t_s", "v_mps", "omega_radps")


@dataclass(frozen=True)
class RouteStep:
    """One parsed DSL command: verb, numeric arguments in SI units (speeds m/s, angles rad,
    rates rad/s, times s, positions m), the ``reverse`` flag, and its 1-based line number."""

    verb: str
    args: tuple[float, ...]
    reverse: bool
    line: int


def _num(tok: str, name: str, err) -> float:
    try:
        val = float(tok)
    except ValueError:
        raise err(f"{name}: {tok!r} is not a number") from None
    if not math.isfinite(val):
        raise err(f"{name}: {tok!r} is not finite")
    return val


def _parse_line(verb: str, toks: list[str], limits: Limits, err) -> tuple[tuple[float, ...], bool]:
    """Arguments of one DSL line in SI units, checked against the limits."""
    lo, hi = _ARGS[verb]
    reverse = verb == "moveto" and len(toks) > 2 and toks[-1].lower() == "reverse"
    if reverse:
        toks = toks[:-1]
    if verb == "moveto" and "reverse" in (t.lower() for t in toks):
        raise err(f"'reverse' must be the last argument (usage: {_USAGE[verb]})")
    if verb == "moveto" and len(toks) == 4:
        raise err(f"unknown option {toks[-1]!r} (expected 'reverse'; usage: {_USAGE[verb]})")
    if not lo <= len(toks) <= (3 if verb == "moveto" else hi):
        want = f"{lo}" if lo == hi else f"{lo} to {hi}"
        raise err(f"'{verb}' takes {want} arguments (usage: {_USAGE[verb]}), got {len(toks) + reverse}")
    names = _USAGE[verb].replace("[", "").replace("]", "").split()[1:]
    vals = [_num(tok, name, err) for tok, name in zip(toks, names, strict=False)]
    vmax, wmax = limits.max_speed_mps, limits.max_yaw_rate_radps
    if verb in ("move", "stop") and vals[-1] <= 0:
        raise err(f"DURATION must be > 0 s, got {vals[-1]:g}")
    if verb == "move":
        if abs(vals[0]) > vmax:
            raise err(f"|V| = {abs(vals[0]):g} m/s is above the limit max_speed_mps = {vmax:g}")
        if abs(vals[1]) > wmax:
            raise err(f"|OMEGA| = {abs(vals[1]):g} rad/s is above the limit max_yaw_rate_radps = {wmax:g}")
    elif verb == "spin":
        rate = math.radians(vals[1]) if len(vals) > 1 else min(math.radians(DEFAULT_SPIN_RATE_DEGPS), wmax)
        if rate <= 0:
            raise err(f"RATE_DEGPS must be > 0 °/s, got {vals[1]:g}")
        if rate > wmax * (1 + 1e-12):
            raise err(f"RATE_DEGPS = {vals[1]:g} °/s is above the limit max_yaw_rate_radps = {wmax:g}")
        vals = [math.radians(vals[0]), rate]
    elif verb == "moveto":
        speed = vals[2] if len(vals) > 2 else min(DEFAULT_MOVETO_SPEED_MPS, vmax)
        if speed <= 0 or speed > vmax:
            raise err(f"SPEED must be in (0, max_speed_mps = {vmax:g}] m/s, got {speed:g}")
        vals = [vals[0], vals[1], speed]
    return tuple(vals), reverse


def parse_route(lines: list[str] | str, limits: Limits, *, source: str = "<route>") -> list[RouteStep]:
    """Parse DSL text (a string, or a list with one line per element) into :class:`RouteStep`.

    Raises :class:`RouteError` ``(file=source, field="route line N")`` naming the problem.
    """
    if isinstance(lines, str):
        lines = lines.splitlines()
    steps = []
    for n, raw in enumerate(lines, start=1):
        toks = raw.split("#", 1)[0].split()
        if not toks:
            continue

        def err(reason: str, n: int = n) -> RouteError:
            return RouteError(reason, file=source, field=f"route line {n}")

        verb = toks[0].lower()
        if verb not in _ARGS:
            raise err(f"unknown command {toks[0]!r} (expected one of {', '.join(_ARGS)})")
        args, reverse = _parse_line(verb, toks[1:], limits, err)
        steps.append(RouteStep(verb, args, reverse, n))
    if not steps:
        raise RouteError("route has no commands", file=source)
    return steps


class _Emitter:
    """Collects command rows while a noise-free :class:`Stepper` follows them, so closed-loop
    commands can read the state the replay will have at their time."""

    def __init__(self, stepper: Stepper, command_hz: float):
        self.stepper = stepper
        self.period_s = 1.0 / command_hz
        self.t_s = 0.0  # end of the route so far [s]
        self.rows: list[tuple[float, float, float]] = []

    def _emit(self, t: float, v: float, w: float) -> None:
        if self.rows:
            self.stepper.advance_to(t, self.rows[-1][1], self.rows[-1][2])
        self.rows.append((t, v, w))

    def hold(self, v: float, w: float, duration_s: float) -> None:
        """Command (v, ω) for ``duration_s``, repeated every command period (teleop style)."""
        t0, j = self.t_s, 0
        while j * self.period_s < duration_s - TIME_EPS_S:
            self._emit(t0 + j * self.period_s, v, w)
            j += 1
        self.t_s = t0 + duration_s

    def state(self) -> tuple[float, float, float, float, float]:
        """(x, y, θ, v, ω) at the current route end (after the last row held until then)."""
        if self.rows:
            self.stepper.advance_to(self.t_s, self.rows[-1][1], self.rows[-1][2])
        return self.stepper.state

    def tick(self, v: float, w: float) -> None:
        """Command (v, ω) for one command period (closed loop)."""
        self._emit(self.t_s, v, w)
        self.t_s += self.period_s

    def settle(self, max_s: float = 60.0) -> None:
        """Command zero until the vehicle is at rest (v = ω = 0 exactly)."""
        t_stop = self.t_s + max_s
        while self.t_s < t_stop:
            _, _, _, v, w = self.state()
            if v == 0.0 and w == 0.0:
                return
            self.tick(0.0, 0.0)


def _spin(em: _Emitter, angle_rad: float, rate_radps: float, limits: Limits) -> None:
    """Open-loop spin: ω* = ±r for |Δ|/r. Turned angle = r·T exactly once the ramp-down after
    the command is included, provided T ≥ r/α_max; so r = min(rate, sqrt(α_max |Δ|))."""
    if abs(angle_rad) < 1e-12:
        return
    rate = min(rate_radps, math.sqrt(limits.max_yaw_accel_radps2 * abs(angle_rad)))
    em.hold(0.0, math.copysign(rate, angle_rad), abs(angle_rad) / rate)


def _moveto(em: _Emitter, step: RouteStep, limits: Limits, source: str) -> None:
    """Stop, turn in place to face (x, y) (or face away with ``reverse``), then drive straight
    under closed loop: v* = ±min(SPEED, sqrt(2·f·a_max·d)) with d the along-track distance left,
    ω* = k·(bearing error) while farther than MOVETO_HEADING_OFF_M; stop when d < tol."""
    tx, ty, speed = step.args
    sign = -1.0 if step.reverse else 1.0
    err = RouteError
    field = f"route line {step.line}"
    em.settle()
    x, y, th, _, _ = em.state()
    if math.hypot(tx - x, ty - y) < MOVETO_STOP_TOL_M:
        return
    facing = math.atan2(ty - y, tx - x) + (math.pi if step.reverse else 0.0)
    _spin(em, float(wrap_angles(facing - th)), limits.max_yaw_rate_radps, limits)
    em.settle()
    a_c = MOVETO_DECEL_FRACTION * limits.max_accel_mps2
    budget = 3.0 * math.hypot(tx - x, ty - y) / speed + 30.0
    t_give_up = em.t_s + budget
    while em.t_s < t_give_up:
        x, y, th, _, _ = em.state()
        ex, ey = tx - x, ty - y
        ux, uy = sign * math.cos(th), sign * math.sin(th)
        d = ex * ux + ey * uy
        if d < MOVETO_STOP_TOL_M:
            break
        w = 0.0
        if math.hypot(ex, ey) > MOVETO_HEADING_OFF_M:
            w = MOVETO_HEADING_GAIN * math.atan2(ux * ey - uy * ex, d)
            w = max(-limits.max_yaw_rate_radps, min(limits.max_yaw_rate_radps, w))
        em.tick(sign * min(speed, math.sqrt(2.0 * a_c * d)), w)
    else:
        raise err(f"moveto ({tx:g}, {ty:g}) did not converge within {budget:.1f} s", file=source, field=field)
    em.settle()
    x, y, *_ = em.state()
    miss = math.hypot(tx - x, ty - y)
    if miss > MOVETO_REACH_TOL_M:
        raise err(f"moveto ({tx:g}, {ty:g}) stopped {miss:.3f} m from the target", file=source, field=field)


def compile_route(
    lines: list[str] | str,
    start_xy_yaw: tuple[float, float, float],
    limits: Limits,
    *,
    command_hz: float = 10.0,
    source: str = "<route>",
    step_hz: float = 200.0,
) -> CommandLog:
    """Compile DSL text to a ``command_hz`` command log, starting at rest at ``start_xy_yaw``
    (x [m], y [m], θ [rad]). Open-loop commands (move, spin, stop) are emitted as they are (the
    replay's rate limits shape the motion); ``moveto`` runs a noise-free closed-loop replay at
    ``step_hz`` to choose its commands. The log ends at the end of the last command."""
    if not (math.isfinite(command_hz) and command_hz > 0):
        raise ValueError(f"command_hz must be > 0, got {command_hz!r}")
    steps = parse_route(lines, limits, source=source)
    em = _Emitter(Stepper(start_xy_yaw, limits, step_hz), command_hz)
    for st in steps:
        if st.verb == "move":
            em.hold(st.args[0], st.args[1], st.args[2])
        elif st.verb == "stop":
            em.hold(0.0, 0.0, st.args[0])
        elif st.verb == "spin":
            _spin(em, st.args[0], st.args[1], limits)
        else:
            _moveto(em, st, limits, source)
    if not em.rows:
        raise RouteError("route produces no commands", file=source)
    t, v, w = (np.array(c, dtype=float) for c in zip(*em.rows, strict=True))
    return CommandLog(t_s=t, v_mps=v, omega_radps=w, duration_s=em.t_s)


def route_duration(log: CommandLog) -> float:
    """Length of a route [s] (the replay covers t = 0 … this)."""
    return float(log.duration_s)


def path_inside(
    truth: Truth, xmin: float, ymin: float, xmax: float, ymax: float, margin: float = 0.0
) -> tuple[float, float, float] | None:
    """First sample (t [s], x [m], y [m]) of the trajectory outside the rectangle shrunk by
    ``margin`` [m] on every side, or None when the whole path stays inside."""
    x, y = truth.x_m, truth.y_m
    bad = (x < xmin + margin) | (x > xmax - margin) | (y < ymin + margin) | (y > ymax - margin)
    idx = np.flatnonzero(bad)
    if idx.size == 0:
        return None
    i = int(idx[0])
    return float(truth.t_s[i]), float(x[i]), float(y[i])


def _csv_err(path: str, line: int, reason: str, column: str | None = None) -> RouteError:
    where = f"line {line}" + (f", column {column}" if column else "")
    return RouteError(reason, file=path, field=where)


def _parse_duration_comment(text: str, path: str, line: int) -> float | None:
    """``# duration_s=12.5`` → 12.5; other comments → None."""
    m = re.fullmatch(r"#\s*duration_s\s*=(.*)", text.strip())
    if m is None:
        return None
    val = m.group(1).strip()
    try:
        d = float(val)
    except ValueError:
        raise _csv_err(path, line, f"duration_s {val!r} is not a number") from None
    if not math.isfinite(d) or d < 0:
        raise _csv_err(path, line, f"duration_s {val!r} must be finite and >= 0")
    return d


def _header_columns(header: list[str], path: str, line: int) -> list[int]:
    """Indices of ``t_s, v_mps, omega_radps`` in the header (other columns are ignored)."""
    dup = {c for c in header if header.count(c) > 1}
    if dup:
        raise _csv_err(path, line, f"duplicated column(s) {sorted(dup)}")
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise _csv_err(path, line, f"missing column(s) {missing}; header must include {','.join(COLUMNS)}")
    return [header.index(c) for c in COLUMNS]


def _row_values(rec: list[str], n_fields: int, cols: list[int], path: str, line: int) -> list[float]:
    """(t, v, ω) of one data row, each finite."""
    if len(rec) != n_fields:
        raise _csv_err(path, line, f"expected {n_fields} fields, got {len(rec)}")
    vals = []
    for c, name in zip(cols, COLUMNS, strict=True):
        try:
            val = float(rec[c])
        except ValueError:
            raise _csv_err(path, line, f"{rec[c].strip()!r} is not a number", name) from None
        if not math.isfinite(val):
            raise _csv_err(path, line, f"{rec[c].strip()!r} is not finite", name)
        vals.append(val)
    return vals


def read_command_log(path: str | Path) -> CommandLog:
    """Read a command-log CSV (docs/routes.md): header with ``t_s,v_mps,omega_radps`` (any order;
    other columns are ignored), one command per row; ``#`` lines are comments, and an optional
    ``# duration_s=<s>`` comment gives the route length (default: the last row's time, relative
    to the first row). Times are shifted so the first row is at t = 0.

    Raises :class:`RouteError` (file, ``line N, column C``) for an unreadable or empty file, a
    missing or duplicated column, a wrong field count, non-numeric or non-finite values, or
    times that do not strictly increase.
    """
    p = str(path)
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise RouteError(f"cannot read command log: {exc}", file=p) from None
    header: list[str] | None = None
    duration: float | None = None
    rows: list[list[float]] = []
    for n, rec in enumerate(csv.reader(text.splitlines()), start=1):
        if not rec or all(not f.strip() for f in rec):
            continue
        if rec[0].lstrip().startswith("#"):
            d = _parse_duration_comment(",".join(rec), p, n)
            duration = d if d is not None else duration
            continue
        if header is None:
            header = [f.strip() for f in rec]
            cols = _header_columns(header, p, n)
            continue
        vals = _row_values(rec, len(header), cols, p, n)
        if rows and vals[0] <= rows[-1][0]:
            raise _csv_err(p, n, f"time {vals[0]!r} does not increase (previous row {rows[-1][0]!r})", "t_s")
        rows.append([*vals, n])
    if header is None:
        raise RouteError("command log is empty (no header line)", file=p)
    if not rows:
        raise RouteError("command log has a header but no rows", file=p)
    arr = np.array(rows, dtype=float)
    t = arr[:, 0] - arr[0, 0]
    if np.any(np.diff(t) <= 0):  # a huge offset can merge stamps after the shift
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise _csv_err(p, int(arr[i, 3]), "time does not increase after shifting to start at 0", "t_s")
    dur = float(t[-1]) if duration is None else duration
    if dur < t[-1]:
        raise RouteError(f"duration_s={dur!r} is before the last command at t={t[-1]!r}", file=p)
    return CommandLog(t_s=t, v_mps=arr[:, 1].copy(), omega_radps=arr[:, 2].copy(), duration_s=dur)


def write_command_log(log: CommandLog, path: str | Path) -> None:
    """Write ``log`` as CSV (``# duration_s=`` comment, header, one row per command; floats in
    shortest round-trip form so :func:`read_command_log` returns identical arrays). Atomic:
    written to a temporary file in the same directory, then ``os.replace``d."""
    p = Path(path)
    lines = [f"# duration_s={log.duration_s!r}", ",".join(COLUMNS)]
    lines += [
        f"{t!r},{v!r},{w!r}"
        for t, v, w in zip(log.t_s.tolist(), log.v_mps.tolist(), log.omega_radps.tolist(), strict=True)
    ]
    atomic_write_text(p, "\n".join(lines) + "\n")
