"""identify's still-air check as ArduCopter SITL flew it (2026-12-24, `INS_GYRO_FILTER` 20, its default):
`offboard identify --engage --arm --takeoff 5 --tlog F` chose NDO −84 rad/s (the noise rule; the margin checks
kept it), flew it in still air with and without the observer, found it worse, slowed it to −50 and flew that.

From the recording alone (the autopilot's ATTITUDE as the service received it; the windows located by the
service's own PARAM_VALUE announcements: the design's NDO_L when a design is applied, NDO_ON 0 when the
observer is switched off), independently of identify's arithmetic:
* the observer gains flown are the poles identify reported (L = 1 − e^{pT} at T = 10 ms);
* with −84 the tilt RMS is several times the one without the observer, and its spectrum peaks at 14–19 Hz:
  the mode ArduCopter's 20 Hz gyro low-pass makes, which the first-order fit cannot hold (D19);
* with −50 the tilt is no worse than without (within the check's 1.5×): the mode is still the largest
  above 2 Hz (16.8 Hz), as it was at −50 on 12-22, but 19× smaller in RMS.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.replay.recorded import OURS, frames

NAME = "ap_identify_still_air"
SETTLE_S, WINDOW_S = 1.0, 5.0


def _recording(name: str = NAME) -> tuple[list[tuple[float, str, float]], np.ndarray]:
    """(our PARAM_VALUE announcements of NDO_L / NDO_ON as (autopilot s, name, value); ATTITUDE rows
    (autopilot s, roll, pitch) of the vehicle)."""
    marks: list[tuple[float, str, float]] = []
    rows: list[tuple[float, float, float]] = []
    boot_minus_unix: float | None = None  # the autopilot's clock against the tlog's, from its last ATTITUDE
    for msg in frames(name):
        kind = msg.get_type()
        if kind == "ATTITUDE" and msg.get_srcComponent() == 1:
            t = msg.time_boot_ms / 1000.0
            boot_minus_unix = t - msg._timestamp
            rows.append((t, msg.roll, msg.pitch))
        elif (kind == "PARAM_VALUE" and msg.get_srcComponent() == OURS and msg.param_id in ("NDO_L", "NDO_ON")
              and boot_minus_unix is not None):
            marks.append((msg._timestamp + boot_minus_unix, msg.param_id, float(msg.param_value)))
    return marks, np.array(rows)


def _window(att: np.ndarray, start_s: float) -> np.ndarray:
    sel = (att[:, 0] >= start_s + SETTLE_S) & (att[:, 0] < start_s + SETTLE_S + WINDOW_S)
    return att[sel]


def _tilt_rms_deg(w: np.ndarray) -> float:
    return math.degrees(math.sqrt(float(np.mean(w[:, 1] ** 2 + w[:, 2] ** 2))))


def _peak_hz(w: np.ndarray) -> float:
    """The frequency of the largest roll/pitch power above 2 Hz (the hold's slow wander excluded)."""
    spectra = [np.abs(np.fft.rfft((w[:, i] - w[:, i].mean()) * np.hanning(len(w)))) ** 2 for i in (1, 2)]
    f = np.fft.rfftfreq(len(w), d=float(np.median(np.diff(w[:, 0]))))
    power = spectra[0] + spectra[1]
    band = f > 2.0
    return float(f[band][np.argmax(power[band])])


@pytest.fixture(scope="module")
def tries() -> list[dict[str, float]]:
    marks, att = _recording()
    designs = [(t, v) for t, n, v in marks if n == "NDO_L"]
    offs = [t for t, n, v in marks if n == "NDO_ON" and v == 0.0]
    assert len(designs) == 2 and len(offs) == 2, marks  # two designs flown, each then without its observer
    out = []
    for (t_on, gain), t_off in zip(designs, offs, strict=True):
        assert t_on < t_off
        w_on, w_off = _window(att, t_on), _window(att, t_off)
        assert len(w_on) > 450 and len(w_off) > 450  # 5 s of ATTITUDE at 100 Hz
        out.append({"pole": math.log(1.0 - gain) / 0.01, "on": _tilt_rms_deg(w_on), "off": _tilt_rms_deg(w_off),
                    "peak_hz": _peak_hz(w_on)})
    return out


def test_the_gains_flown_are_the_poles_identify_chose(tries: list[dict[str, float]]) -> None:
    assert [round(t["pole"], 1) for t in tries] == [-84.0, -50.0]


def test_the_fast_observer_is_the_gyro_filters_mode_and_the_slowed_one_is_not(tries: list[dict[str, float]]) -> None:
    fast, slow = tries
    assert fast["on"] > 5.0 * fast["off"], fast  # identify printed 0.0481 against 0.0040 deg
    assert 14.0 <= fast["peak_hz"] <= 19.0, fast  # below the 20 Hz cutoff, as on 12-22 (16.3 Hz)
    assert slow["on"] <= 1.5 * slow["off"], slow  # 0.0026 against 0.0036 deg: kept
    assert fast["off"] == pytest.approx(slow["off"], rel=0.5)  # the same hold without the observer


def test_identifys_mode_finder_names_the_filters_mode_in_both_designs() -> None:
    """offboard.control.still_air.mode_of on the recorded windows (errors = level − angle): with −84 the 16 Hz
    mode is nearly all of the tilt power; with −50, which the RMS check kept, it is still there (≥ 30 % of the
    power, many times the no-NDO window's) — what identify now reports, with where a notch would go (D21)."""
    from offboard.control.still_air import mode_of

    marks, att = _recording()
    designs = [(t, v) for t, n, v in marks if n == "NDO_L"]
    offs = [t for t, n, v in marks if n == "NDO_ON" and v == 0.0]
    modes = []
    for (t_on, _), t_off in zip(designs, offs, strict=True):
        on, off = ([(-r[1], -r[2], 0.0) for r in _window(att, t)] for t in (t_on, t_off))
        modes.append((mode_of(on, off, 100.0), mode_of(off, off, 100.0)))
    (fast, fast_alone), (slow, _) = modes
    assert fast is not None and slow is not None and fast_alone is not None
    assert fast.excited and 14.0 <= fast.freq_hz <= 19.0 and fast.share > 0.9, fast
    assert slow.excited and 14.0 <= slow.freq_hz <= 19.0 and slow.share >= 0.3, slow
    assert not fast_alone.excited  # a window against itself: no excess


@pytest.mark.parametrize(("name", "notch"), [("ap_identify_250hz_no_notch", False), ("ap_identify_250hz_notch", True)])
def test_at_250_hz_the_mode_is_excited_without_the_notch_and_not_with_it(name: str, notch: bool) -> None:
    """identify at 250 Hz on ArduCopter SITL (2026-12-24 22:56 and 22:58 UTC): on a base without a notch (the
    shipped 250 Hz preset with its notch removed and its bound at 10) it chose NDO −25.6 rad/s and its check named
    a 16.8 Hz mode (81 % and 51 % of the tilt power, 147x and 68x the no-NDO window's); on the shipped base (NDO
    −22, the notch at 18 Hz, D21) the largest peak above 4 Hz was about as large without the observer (1.4–1.5x):
    not excited, and the kept try held the tilt as without the observer (0.0022 against 0.0023°)."""
    from offboard.control.still_air import mode_of

    marks, att = _recording(name)
    ons = [t for t, n, v in marks if n == "NDO_ON" and v == 1.0]
    offs = [t for t, n, v in marks if n == "NDO_ON" and v == 0.0]
    assert len(ons) == 2 and len(offs) == 2, marks  # two designs, each flown with its observer and without
    rate = (len(att) - 1) / (att[-1, 0] - att[0, 0])
    assert rate == pytest.approx(250.0, rel=0.01)
    for t_on, t_off in zip(ons, offs, strict=True):
        on, off = ([(-r[1], -r[2], 0.0) for r in _window(att, t)] for t in (t_on, t_off))
        assert len(on) > 1200 and len(off) > 1200  # 5 s at 250 Hz
        m = mode_of(on, off, 250.0)
        assert m is not None
        if notch:
            assert not m.excited and m.excess < 3.0, m
        else:
            assert m.excited and 16.0 <= m.freq_hz <= 18.0 and m.excess > 20.0, m
    if notch:
        last_on, last_off = (_window(att, t) for t in (ons[-1], offs[-1]))
        assert _tilt_rms_deg(last_on) <= 1.2 * _tilt_rms_deg(last_off)
