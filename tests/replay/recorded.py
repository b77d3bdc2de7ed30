"""Reading the real-SITL flights recorded with our own ``--tlog`` (tests/data/sitl/, see its README.md)."""

from __future__ import annotations

import lzma
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from offboard.link.flavours import flavour_spec
from offboard.link.sequence import SequenceGaps
from offboard.service.flight import Excitation

DATA = Path(__file__).resolve().parents[1] / "data" / "sitl"
OURS = 191  # the service's component id


def tlog_path(name: str) -> Path:
    """The decompressed recording (pymavlink reads files: the copy is cached beside the data)."""
    raw = lzma.decompress((DATA / f"{name}.tlog.xz").read_bytes())
    path = DATA.parent / ".cache" / f"{name}.tlog"
    path.parent.mkdir(exist_ok=True)
    if not path.exists() or path.stat().st_size != len(raw):
        part = path.with_suffix(f".{os.getpid()}.part")  # two test workers may decompress it at once
        part.write_bytes(raw)
        os.replace(part, path)
    return path


def frames(name: str | Path) -> Iterator[Any]:
    """Every message of a recording (a name in tests/data/sitl, or a .tlog's path), in order, each with
    ``_timestamp`` (s, Unix) as recorded."""
    path = name if isinstance(name, Path) else tlog_path(name)
    m = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    try:
        while (msg := m.recv_match()) is not None:
            if msg.get_type() != "BAD_DATA":
                yield msg
    finally:
        m.close()


@dataclass(frozen=True)
class Stream:
    """The autopilot's ATTITUDE stream: time_boot_ms and, before each sample, its frames lost (sequence gaps)."""

    t_ms: list[int]
    lost_before: list[int]

    def rate_over_last(self, n: int) -> float:
        """The rate streamed over the last ``n`` samples: their count over their span."""
        w = self.t_ms[-n:]
        return 1000.0 * (len(w) - 1) / (w[-1] - w[0])


def attitude_stream(name: str, sysid: int = 1, compid: int = 1) -> Stream:
    seq = SequenceGaps()
    t: list[int] = []
    lost: list[int] = []
    seen = 0
    for m in frames(name):
        if m.get_srcSystem() != sysid or m.get_srcComponent() == OURS:
            continue
        seq.feed(m.get_seq())
        if m.get_type() == "ATTITUDE" and m.get_srcComponent() == compid:
            t.append(int(m.time_boot_ms))
            lost.append(seq.missing - seen)
            seen = seq.missing
    return Stream(t, lost)


def excitation_rows(name: str | Path, axis: int) -> list[tuple[int, float, float]]:
    """(time_boot_ms, body-rate setpoint we sent on ``axis``, the body rate the autopilot reported) for every
    ATTITUDE answered with a rates setpoint — what `identify` logs live (service/flight.py, ExcitationLog)."""
    field = ("body_roll_rate", "body_pitch_rate", "body_yaw_rate")[axis]
    speed = ("rollspeed", "pitchspeed", "yawspeed")[axis]
    measured: dict[int, float] = {}
    sent: dict[int, float] = {}
    for m in frames(name):  # (the answer is recorded before the sample it answers: joined by time_boot_ms)
        kind = m.get_type()
        if kind == "ATTITUDE" and m.get_srcComponent() == 1:
            measured[int(m.time_boot_ms)] = float(getattr(m, speed))
        elif kind == "SET_ATTITUDE_TARGET" and m.get_srcComponent() == OURS and m.type_mask & 128:
            sent.setdefault(int(m.time_boot_ms), float(getattr(m, field)))
    return [(t, u, measured[t]) for t, u in sorted(sent.items()) if t in measured]


def attitude_excitation_rows(name: str | Path, axis: int) -> list[tuple[int, float, float]]:
    """The attitude output's (time_boot_ms, angle setpoint we sent on ``axis``, the angle the autopilot reported)
    for every ATTITUDE answered with an attitude setpoint, as `identify` logs them live (service/flight.py): yaw
    as the offset from the heading held, which is the yaw setpoint's median."""
    from offboard.link.frames import euler_from_quat

    measured: dict[int, tuple[float, float, float]] = {}
    sent: dict[int, tuple[float, float, float]] = {}
    for m in frames(name):
        kind = m.get_type()
        if kind == "ATTITUDE" and m.get_srcComponent() == 1:
            measured[int(m.time_boot_ms)] = (float(m.roll), float(m.pitch), float(m.yaw))
        elif kind == "SET_ATTITUDE_TARGET" and m.get_srcComponent() == OURS and not m.type_mask & 128:
            q = (float(m.q[0]), float(m.q[1]), float(m.q[2]), float(m.q[3]))
            sent.setdefault(int(m.time_boot_ms), euler_from_quat(q))
    rows = [(t, sp, measured[t]) for t, sp in sorted(sent.items()) if t in measured]
    if axis < 2:
        return [(t, sp[axis], y[axis]) for t, sp, y in rows]
    heading = sorted(sp[2] for _, sp, _ in rows)[len(rows) // 2]
    return [(t, math.remainder(sp[2] - heading, 2 * math.pi), math.remainder(y[2] - heading, 2 * math.pi))
            for t, sp, y in rows]


Row = tuple[int, float, float]


def doublet_train(rows: list[Row], after: float, signal: Excitation, total_s: float) -> tuple[int, list[Row]]:
    """The doublet train flown after ``after`` (ms), cut as the service logged it live: it starts on the first
    sample from which every setpoint sent is the train's value at that sample's time (between two axes the law
    flies, and on PX4 the law's yaw was sending 10 deg/s and more)."""

    def train(start: int) -> list[Row]:
        return [r for r in rows if start <= r[0] and (r[0] - start) / 1000.0 < total_s]

    def is_the_train(start: int) -> bool:
        return all(abs(u - (signal((t - start) / 1000.0) or 0.0)) < 1e-6 for t, u, _ in train(start))

    start = next(t for t, _, _ in rows if t > after and is_the_train(t))
    return start, train(start)


def modes(name: str, flavour: str) -> list[tuple[float, str, bool]]:
    """(time, mode, armed) at every change, from the autopilot's HEARTBEATs as the service decodes them."""
    spec = flavour_spec(flavour)
    out: list[tuple[float, str, bool]] = []
    for m in frames(name):
        if m.get_type() != "HEARTBEAT" or m.get_srcComponent() != 1:
            continue
        mode = spec.mode_by_custom(int(m.custom_mode))
        armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        state = (mode.name if mode else f"?{m.custom_mode:#x}", armed)
        assert state[0] == mavutil.mode_string_v10(m)  # our flavour facts name the modes as pymavlink does
        if not out or out[-1][1:] != state:
            out.append((m._timestamp, *state))
    return out


def doublet_trains(name: str | Path, amplitude_deg: float = 10.0,
                   output: str = "rates") -> dict[str, tuple[float, list[Row]]]:
    """Per axis: (the check half's start, s, the doublet train's rows) of recording ``name``, cut as identify
    cut them live."""
    from offboard.service.identify import AXES, doublets

    signal, split_s, total_s = doublets(math.radians(amplitude_deg))
    rows_of = excitation_rows if output == "rates" else attitude_excitation_rows
    out: dict[str, tuple[float, list[Row]]] = {}
    after = 0.0
    for axis, axis_name in enumerate(AXES):
        start, seg = doublet_train(rows_of(name, axis), after, signal, total_s)
        out[axis_name] = (start / 1000.0 + split_s, seg)
        after = start + 1000 * total_s
    return out


def refit_identification(name: str, amplitude_deg: float = 10.0, max_delay_s: float = 0.1,
                         output: str = "rates") -> dict[str, tuple[Any, dict[str, Any]]]:
    """Per axis: (the fit of the doublets cut from recording ``name``, the fit ``name``.live.toml says identify
    made of them in flight). ``max_delay_s``: the delay bound of the fit (0.1 s, as identify had it live)."""
    import tomllib

    from offboard.control.identify import fit_first_order, fit_second_order

    live = tomllib.loads((DATA / f"{name}.live.toml").read_text())["identification"]
    fit_of = fit_first_order if output == "rates" else fit_second_order
    out: dict[str, tuple[Any, dict[str, Any]]] = {}
    for axis_name, (split, seg) in doublet_trains(name, amplitude_deg, output).items():
        fit = fit_of([t / 1000.0 for t, _, _ in seg], [u for _, u, _ in seg], [y for _, _, y in seg],
                     split_s=split, max_delay_s=max_delay_s)
        out[axis_name] = (fit, live[axis_name])
    return out


def same_fit(fit: Any, live: dict[str, Any]) -> bool:
    """The refit is the live one: sample count and delay exact, τ (or ω_n and ζ) and gain to 0.1 %, check VAF to
    0.001."""
    model = ((fit.tau_s, live.get("tau_s", math.nan)),) if fit.order == 1 else (
        (fit.omega_n_rad_s, live.get("omega_n_rad_s", math.nan)), (fit.zeta, live.get("zeta", math.nan)))
    return bool(
        fit.samples == live["samples"] and abs(fit.delay_s - live["delay_s"]) < 1e-9
        and all(abs(got / want - 1) < 1e-3 for got, want in model) and abs(fit.gain / live["gain"] - 1) < 1e-3
        and abs(fit.vaf_check - live["vaf_check"]) < 1e-3
    )
