"""The TCP vibration figures (wtp.teach.vibration): the hands-off figure measures the arm at rest, neither
the band-pass's response to a stop nor the guided motion before it, and does not hide a vibration; over
random tools up to the payload (long bars among them) released while moving, the arm at rest hands off
vibrates under the issue's 2 um, measured and true."""

import numpy as np
import pytest
from scipy.signal import butter, sosfreqz

from wtp.teach.scenario import scenario_from_dict
from wtp.teach.session import TeachSession
from wtp.teach.vibration import REST_SETTLE_S, VIBRATION_BAND_HZ, band_motion_m, hands_off_at_rest, vibration_rms_um

DT = 0.002


def _stop_then(vibration_um: float, frequency_hz: float = 20.0):
    """3 s guided at 87 mm/s along x, an instant stop at the release, then 3 s hands off with a sinusoid of
    `vibration_um` amplitude along y: (t, p, hands_on)."""
    t = np.arange(0.0, 6.0, DT)
    hands_on = t < 3.0
    p = np.zeros((t.size, 3))
    p[:, 0] = 0.087 * np.minimum(t, 3.0)
    p[~hands_on, 1] = 1e-6 * vibration_um * np.sin(2 * np.pi * frequency_hz * (t[~hands_on] - 3.0))
    return t, p, hands_on


def test_the_stop_at_a_release_is_not_counted_as_vibration():
    """An instant stop from 87 mm/s with nothing after it: hands off without the rest rule reads tens of um
    (the zero-phase band-pass's response to the stop); at rest it reads nothing."""
    t, p, hands_on = _stop_then(0.0)
    band = band_motion_m(t, p)
    assert vibration_rms_um(band, ~hands_on) > 20.0
    rest = hands_off_at_rest(t, p, hands_on)
    assert rest.any() and np.all(t[rest] > 3.0 + REST_SETTLE_S)
    assert vibration_rms_um(band, rest) < 0.05


@pytest.mark.parametrize("amplitude_um, frequency_hz", [(2.0, 10.0), (3.0, 20.0), (200.0, 8.0), (50.0, 35.0)])
def test_a_vibration_at_rest_is_measured_as_it_is(amplitude_um, frequency_hz):
    """A sinusoid after the stop reads its RMS (amplitude / sqrt 2) times the band-pass's gain at its frequency
    (twice through the Butterworth: 0.5 at the band's edges) within 5 %, from 2 um to 200 um: an oscillation
    does not count as travel, so it cannot exclude itself."""
    sos = butter(4, VIBRATION_BAND_HZ, btype="bandpass", fs=1.0 / DT, output="sos")
    gain = float(np.abs(sosfreqz(sos, [frequency_hz], fs=1.0 / DT)[1][0]) ** 2)
    t, p, hands_on = _stop_then(amplitude_um, frequency_hz)
    rest = hands_off_at_rest(t, p, hands_on)
    assert rest.sum() > 0.8 * (3.0 - 2 * REST_SETTLE_S) / DT
    measured = vibration_rms_um(band_motion_m(t, p), rest)
    assert measured == pytest.approx(gain * amplitude_um / np.sqrt(2.0), rel=0.05)


def test_travel_and_the_next_grasp_are_left_out():
    """Hands off, the TCP creeps 1 s at 5 mm/s, then rests, then the hands take it again: only the rest from
    REST_SETTLE_S after the creep to REST_SETTLE_S before the grasp counts."""
    t = np.arange(0.0, 5.0, DT)
    hands_on = (t < 1.0) | (t >= 4.0)
    p = np.zeros((t.size, 3))
    p[:, 2] = 0.005 * np.clip(t - 1.0, 0.0, 1.0)
    rest = hands_off_at_rest(t, p, hands_on)
    assert rest.any()
    assert t[rest].min() > 2.0 + REST_SETTLE_S - 2 * DT and t[rest].max() < 4.0 - REST_SETTLE_S


def _random_tool(rng: np.random.Generator) -> str:
    """0.2-7 kg (uniform), centre of mass 0-150 mm from the sensor, compact or a long bar (0.3-0.6 m)."""
    mass = rng.uniform(0.2, 7.0)
    bar = rng.random() < 0.5
    direction = rng.normal(size=3)
    direction[2] = abs(direction[2]) + 0.5
    com = direction / np.linalg.norm(direction) * rng.uniform(0.0, 0.15)
    size = [rng.uniform(0.03, 0.08), rng.uniform(0.03, 0.08), rng.uniform(0.3, 0.6)] if bar else rng.uniform(
        0.03, 0.25, size=3)
    numbers = lambda v: "[" + ", ".join(f"{float(x):.6g}" for x in v) + "]"  # noqa: E731
    return (f'format = 1\nname = "random"\nmass_kg = {mass:.6g}\ncom_m = {numbers(com)}\n'
            f'[geometry]\nshape = "box"\nsize_m = {numbers(size)}\n'
            f'[mount]\nposition_m = {numbers([0.0, 0.0, rng.uniform(0.0, 0.03)])}\n'
            f'rpy_deg = {numbers(rng.uniform(-30, 30, size=3))}\n'
            f'[tcp]\nposition_m = {numbers([*rng.uniform(-0.05, 0.05, size=2), rng.uniform(0.1, 0.45 if bar else 0.25)])}\n'
            f'[grasp]\nposition_m = {numbers([*rng.uniform(-0.05, 0.05, size=2), rng.uniform(0.02, 0.15)])}\n')


@pytest.mark.parametrize("seed", [21, 22, 23])
def test_random_tools_rest_still_after_a_brisk_release(tmp_path, seed):
    """A random tool moved 0.12-0.25 m in 0.5-0.8 s and let go at once or after a short hold (often while the arm
    still moves), default sensor and encoders, static and full compensation: at rest hands off the measured
    TCP vibrates under 2 um with full compensation, and so does the simulator's true TCP (the oracle) on the
    same samples."""
    rng = np.random.default_rng(seed)
    tool = tmp_path / "tool.toml"
    tool.write_text(_random_tool(rng))
    offset = rng.normal(size=3)
    offset *= rng.uniform(0.12, 0.25) / np.linalg.norm(offset)
    offset[2] = abs(offset[2])  # upwards: a long tool's home TCP sits low
    program = {"format": 1, "name": "release", "tool": str(tool), "seed": seed,
               "safety": {"tcp_speed_max_m_s": 1.2, "tcp_angular_speed_max_rad_s": 3.0},
               "hand": {"stiffness_N_m": 900.0, "damping_N_s_m": 30.0, "force_max_N": 60.0},
               "steps": [{"action": "move", "offset_m": offset.tolist(), "duration_s": rng.uniform(0.5, 0.8)},
                         {"action": "hold", "duration_s": float(rng.choice([0.01, 0.3]))},
                         {"action": "release", "duration_s": 1.2}]}
    results = []
    for mode in ("static", "full"):
        session = TeachSession(scenario_from_dict(program, tmp_path / "release.toml"), compensation=mode)
        result = session.run()
        log = session.log
        running = log.view("controlling")
        t, hands_on = log.view("time_s")[running], log.view("hands_on")[running]
        measured, true = log.view("tcp_position")[running], log.view("tcp_true")[running]
        rest = hands_off_at_rest(t, measured, hands_on)
        everything = vibration_rms_um(band_motion_m(t, measured), ~hands_on)
        at_rest = result.summary["vibration_hands_off_um"]
        true_at_rest = vibration_rms_um(band_motion_m(t, true), rest)
        print(f"seed {seed} {mode}: hands off {everything:.1f} um, at rest {at_rest} um (true {true_at_rest} um), "
              f"{rest.sum()} samples")
        assert rest.sum() >= 0.1 / 0.002  # the figure is measured
        results.append((mode, at_rest, true_at_rest))
    # the bound is full compensation's; static (the reference) is printed
    assert all(at_rest < 2.0 and true_at_rest < 2.0 for mode, at_rest, true_at_rest in results if mode == "full"), results
