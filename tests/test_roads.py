"""ISO 8608 random roads, the §4 bump and road time sampling (sim_bridge.roads)."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import welch

from sim_bridge.roads import (
    ROAD_CLASSES,
    BumpParams,
    BumpRoad,
    FlatRoad,
    Iso8608Params,
    half_step_times_s,
    iso8608_psd_m3,
    iso8608_road,
    iso8608_variance_m2,
    sample_road,
)
from sim_bridge.scenarios import load_scenarios

CONFIG = Path(__file__).resolve().parents[1] / "config" / "scenarios.yaml"

# PSD check: Welch (Hann, 2^15-point segments = 328 m, 0.003 cycles/m resolution) averaged in
# third-octave bands from 0.02 to 8 cycles/m. Tolerance per band 10 % (0.41 dB); measured worst
# band 2.4-4.9 % on the configured roads A-C (spread from the few Welch bins in the lowest bands).
PSD_BAND_EDGES_CYCLES_M = np.geomspace(0.02, 8.0, 27)
PSD_BAND_RTOL = 0.10
WELCH_NPERSEG = 2 ** 15


@pytest.fixture(scope="module")
def roads_config():
    return load_scenarios(CONFIG)["road_a"].roads


@pytest.fixture(scope="module")
def iso(roads_config) -> Iso8608Params:
    return roads_config.iso8608


def _short(iso: Iso8608Params, **changes) -> Iso8608Params:
    return dataclasses.replace(iso, **{"length_m": 1000.0, "fade_in_m": 0.0, **changes})


def test_iso_classes_are_geometric_means_of_iso_8608(iso):
    for i, c in enumerate(ROAD_CLASSES):
        assert iso.class_gd_n0_m3[c] == pytest.approx(16e-6 * 4 ** i, rel=1e-12)
    assert iso8608_psd_m3(np.array([0.1]), 16e-6, 0.1, 2.0)[0] == pytest.approx(16e-6)
    assert iso8608_psd_m3(np.array([1.0]), 16e-6, 0.1, 2.0)[0] == pytest.approx(16e-8)


@pytest.mark.parametrize(("road_class", "seed"), [("A", 8608001), ("B", 8608002), ("C", 8608003)])
def test_psd_matches_iso_class_over_band(iso, road_class, seed):
    params = dataclasses.replace(iso, fade_in_m=0.0)  # the full 10 km record
    road = iso8608_road(params, road_class, seed)
    assert road.length_m == pytest.approx(10000.0)
    height_m = road.height_nodes_m[:-1]
    f, psd = welch(height_m, fs=1.0 / params.spacing_m, nperseg=WELCH_NPERSEG)
    g0 = params.class_gd_n0_m3[road_class]
    ratios = []
    for lo, hi in itertools.pairwise(PSD_BAND_EDGES_CYCLES_M):
        m = (f >= lo) & (f < hi)
        target = iso8608_psd_m3(f[m], g0, params.n0_cycles_m, params.waviness)
        ratios.append(psd[m].mean() / target.mean())
    ratios = np.array(ratios)
    assert np.all(np.abs(ratios - 1.0) < PSD_BAND_RTOL), ratios
    # log-log fit of the band values: waviness 2 and the class's G_d(n0)
    m = (f >= PSD_BAND_EDGES_CYCLES_M[0]) & (f <= PSD_BAND_EDGES_CYCLES_M[-1])
    slope, intercept = np.polyfit(np.log10(f[m] / params.n0_cycles_m), np.log10(psd[m]), 1)
    assert -slope == pytest.approx(2.0, abs=0.02)
    assert 10 ** intercept == pytest.approx(g0, rel=0.05)


def test_record_mean_square_is_band_integral_of_iso_psd(iso):
    for road_class in ("A", "C"):
        road = iso8608_road(_short(iso), road_class, 7)
        h = road.height_nodes_m[:-1]
        expected = iso8608_variance_m2(iso, road_class)
        assert np.mean(h ** 2) == pytest.approx(expected, rel=2e-3)
        assert abs(np.mean(h)) < 1e-12
    # class A, 0.01-10 cycles/m: sigma^2 = 16e-6 * 0.1^2 * (1/0.01 - 1/10) = 1.5984e-5 m^2
    assert iso8608_variance_m2(iso, "A") == pytest.approx(1.5984e-5, rel=1e-12)


def test_rms_depends_on_lowest_spatial_frequency(iso):
    narrow = _short(iso, band_min_cycles_m=0.02)
    h_wide = iso8608_road(_short(iso), "B", 3).height_nodes_m
    h_narrow = iso8608_road(narrow, "B", 3).height_nodes_m
    # sigma^2 ~ 1/n_min - 1/n_max: halving the band's width at the bottom nearly halves it
    assert np.var(h_narrow) / np.var(h_wide) == pytest.approx((1 / 0.02 - 0.1) / (1 / 0.01 - 0.1), rel=0.01)


def test_same_seed_same_road_other_seed_other_road(iso):
    p = _short(iso)
    a, b, c = iso8608_road(p, "B", 11), iso8608_road(p, "B", 11), iso8608_road(p, "B", 12)
    assert np.array_equal(a.height_nodes_m, b.height_nodes_m)
    assert np.array_equal(a.slope_nodes, b.slope_nodes)
    assert np.corrcoef(a.height_nodes_m, c.height_nodes_m)[0, 1] < 0.5


def test_road_is_a_function_of_distance_not_of_spacing(iso):
    coarse = iso8608_road(_short(iso, spacing_m=0.01), "C", 5)
    fine = iso8608_road(_short(iso, spacing_m=0.005), "C", 5)
    rms = np.std(coarse.height_nodes_m)
    assert np.max(np.abs(fine.height_nodes_m[::2] - coarse.height_nodes_m)) < 1e-9 * rms


def test_interpolation_matches_sum_of_cosines(iso):
    length_m = 200.0
    p = _short(iso, length_m=length_m)
    seed = 21
    road = iso8608_road(p, "A", seed)
    x_m = np.random.default_rng(0).uniform(0.0, length_m, 400)
    k = np.arange(round(p.band_min_cycles_m * length_m), round(p.band_max_cycles_m * length_m) + 1)
    n_k = k / length_m
    w = np.ones(k.size)
    w[[0, -1]] = 0.5
    amp = np.sqrt(2.0 * w * iso8608_psd_m3(n_k, p.class_gd_n0_m3["A"], p.n0_cycles_m, p.waviness) / length_m)
    phase = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, k[-1] + 1)[k]
    arg = 2.0 * np.pi * np.outer(x_m, n_k) + phase
    h_exact = (amp * np.cos(arg)).sum(axis=1)
    s_exact = (-amp * 2.0 * np.pi * n_k * np.sin(arg)).sum(axis=1)
    h, s = road.evaluate(x_m)
    assert np.max(np.abs(h - h_exact)) < 1e-4 * np.std(h_exact)
    assert np.max(np.abs(s - s_exact)) < 5e-3 * np.std(s_exact)


def test_fade_in_starts_at_rest_and_is_smooth(iso):
    road = iso8608_road(_short(iso, fade_in_m=20.0), "C", 5)
    h, s = road.evaluate(np.array([0.0]))
    assert h[0] == 0.0 and s[0] == 0.0
    x = np.linspace(0.0, 40.0, 40001)
    h, s = road.evaluate(x)
    inner = slice(1, -1)  # np.gradient is one-sided (first order) at the ends
    assert np.max(np.abs(np.gradient(h, x)[inner] - s[inner])) < 1e-3 * np.max(np.abs(s))


def test_time_samples_at_half_steps_and_rate_is_derivative(iso):
    road = iso8608_road(_short(iso), "C", 5)
    speed_m_s, dt_s, duration_s = 100.0 / 3.6, 0.25e-3, 2.0
    smp = sample_road(road, speed_m_s, dt_s, duration_s)
    assert smp.time_s.size == 2 * 8000 + 1
    assert np.allclose(np.diff(smp.time_s), dt_s / 2, rtol=0, atol=1e-15)
    assert smp.time_s[-1] == pytest.approx(duration_s, abs=1e-12)
    h, s = road.evaluate(speed_m_s * smp.time_s)
    assert np.array_equal(smp.height_m, h)
    assert np.array_equal(smp.height_rate_m_s, speed_m_s * s)
    # the rate is the time derivative of the sampled height (trapezoid over each half step)
    dh = np.diff(smp.height_m)
    trap = 0.5 * (smp.height_rate_m_s[1:] + smp.height_rate_m_s[:-1]) * (dt_s / 2)
    assert np.max(np.abs(dh - trap)) < 2e-3 * np.max(np.abs(dh))


def test_run_longer_than_record_is_refused(iso):
    road = iso8608_road(_short(iso), "A", 1)
    with pytest.raises(ValueError, match="road record"):
        sample_road(road, 100.0 / 3.6, 1e-3, 40.0)  # 1111 m on a 1000 m record
    with pytest.raises(ValueError, match="outside"):
        road.evaluate(np.array([-0.1]))


def test_generator_settings_are_validated(iso):
    with pytest.raises(ValueError, match="Nyquist"):
        dataclasses.replace(iso, spacing_m=0.05)  # 10 cycles/m needs < 0.05 m
    with pytest.raises(ValueError, match="integer multiple"):
        dataclasses.replace(iso, spacing_m=0.03)
    with pytest.raises(ValueError, match="band_min"):
        dataclasses.replace(iso, band_min_cycles_m=20.0)
    with pytest.raises(ValueError, match="1/band_min"):
        dataclasses.replace(iso, length_m=50.0)


def test_bump_peak_is_exactly_5_cm_and_length_2_m(roads_config):
    p: BumpParams = roads_config.bump
    assert (p.height_m, p.length_m) == (0.05, 2.0)
    road = BumpRoad(p)
    ds = 1e-4
    x = np.arange(0.0, p.total_length_m + ds / 2, ds)
    h, s = road.evaluate(x)
    assert np.max(h) == 0.05
    assert x[np.argmax(h)] == pytest.approx(p.lead_in_m + p.length_m / 2, abs=ds / 2)
    raised = x[h > 0.0]
    assert raised[0] - p.lead_in_m < ds and p.lead_in_m + p.length_m - raised[-1] < ds
    assert raised[-1] - raised[0] == pytest.approx(2.0, abs=2 * ds)
    # flat lead-in and lead-out, (1 - cos) shape, slope = derivative, C1 at both ends
    assert np.all(h[x < p.lead_in_m] == 0.0) and np.all(h[x > p.lead_in_m + p.length_m] == 0.0)
    quarter = p.lead_in_m + p.length_m / 4
    assert road.evaluate(np.array([quarter]))[0][0] == pytest.approx(0.025, abs=1e-15)
    # central differences err by ~h''·ds/4 where the curvature jumps at the bump ends
    assert np.max(np.abs(np.gradient(h, x) - s)) < 1e-4 * np.max(np.abs(s))
    ends = road.evaluate(np.array([p.lead_in_m, p.lead_in_m + p.length_m]))
    assert np.allclose(ends[0], 0.0, atol=1e-17) and np.allclose(ends[1], 0.0, atol=1e-15)


def test_bump_time_samples_exact(roads_config):
    p = roads_config.bump
    speed_m_s, dt_s = 20.0 / 3.6, 0.25e-3
    smp = sample_road(BumpRoad(p), speed_m_s, dt_s, 6.0)
    t_start = p.lead_in_m / speed_m_s
    tau = (smp.time_s - t_start) * speed_m_s / p.length_m
    on = (tau >= 0) & (tau <= 1)
    expected_rate = np.where(on, 0.5 * p.height_m * 2 * np.pi / p.length_m * speed_m_s
                             * np.sin(2 * np.pi * tau), 0.0)
    assert np.allclose(smp.height_rate_m_s, expected_rate, rtol=0, atol=1e-12)
    assert np.max(smp.height_rate_m_s) == pytest.approx(0.05 / 2 * np.pi * speed_m_s, rel=1e-6)


def test_flat_road_and_half_step_times():
    h, s = FlatRoad().evaluate(np.linspace(0, 1e4, 5))
    assert not h.any() and not s.any()
    t = half_step_times_s(1e-3, 0.01)
    assert t.size == 21 and t[1] == 0.5e-3 and t[-1] == pytest.approx(0.01)
    with pytest.raises(ValueError):
        half_step_times_s(0.0, 1.0)
