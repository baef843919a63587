"""Disturbance and measurement noise: the stated standard deviation holds, at every bandwidth."""

import math

import numpy as np
import pytest

from flatdesign.errors import ParameterError
from flatdesign.simulation.noise import Disturbance, MeasurementNoise, butterworth_stationary

TS = 0.01
#: The Lyapunov solve's relative error grows as the filter's poles approach 1: 2e-9 at 0.005 Hz.
LYAPUNOV_RTOL = 1e-8
#: Relative error allowed on a sample standard deviation: the estimate's own spread for the number of
#: effectively independent samples (bandwidth * duration), at about 4 sigma.
def _std_tolerance(bandwidth_hz, duration_s):
    independent = max(10.0, 2.0 * bandwidth_hz * duration_s)
    return 4.0 / math.sqrt(2.0 * independent)


@pytest.mark.parametrize("bandwidth_hz", [0.005, 0.01, 0.5, 10.0])
def test_filtered_gaussian_keeps_the_stated_std(bandwidth_hz):
    """The old normalization by a 4096-sample impulse response made it 3 % too strong at 0.01 Hz and
    45 % at 0.005 Hz. Averaged over independent seeds, the variance must equal std^2."""
    duration = 4000.0
    t = np.arange(int(duration / TS)) * TS
    std = 0.1
    estimates = [Disturbance(type="gaussian", std=(std, std), seed=s, bandwidth_hz=bandwidth_hz).samples(t, TS)
                 for s in range(8)]
    var = np.mean([np.mean(x**2) for x in estimates])
    tol = _std_tolerance(bandwidth_hz, duration * 8 * 2)
    assert math.sqrt(var) == pytest.approx(std, rel=tol)


#: Independent channels of one draw: a stationary ensemble, the same law at every sample.
ENSEMBLE = 40000


@pytest.mark.parametrize("bandwidth_hz", [0.005, 0.01, 0.5, 10.0])
def test_filtered_gaussian_has_the_stated_std_across_an_ensemble(bandwidth_hz):
    """Every channel starts stationary, so across many channels each sample has exactly the stated
    spread: an estimate over 4e4 independent channels, sharp to 1.4 % (4 sigma) at any bandwidth, where
    one long record at 0.01 Hz is not (8 %: too few independent samples to see the old 3 % error)."""
    std = 0.1
    x = Disturbance(type="gaussian", std=std, value=0.0, seed=4, bandwidth_hz=bandwidth_hz,
                    channels=ENSEMBLE).samples(np.arange(100) * TS, TS)
    assert math.sqrt(np.mean(x**2)) == pytest.approx(std, rel=4.0 / math.sqrt(2.0 * ENSEMBLE))


@pytest.mark.parametrize("bandwidth_hz", [0.005, 0.01, 1.0])
def test_stationary_variance_is_the_h2_norm(bandwidth_hz):
    """The exact variance from the Lyapunov equation equals the impulse response's energy, summed far enough."""
    from scipy import signal
    b, a, _, variance = butterworth_stationary(bandwidth_hz, TS)
    n = int(50 / (bandwidth_hz * TS))  # fifty time constants
    impulse = signal.lfilter(b, a, np.r_[1.0, np.zeros(n - 1)])
    assert variance == pytest.approx(float(np.sum(impulse**2)), rel=LYAPUNOV_RTOL)


def test_the_filter_starts_stationary():
    """No warm-up transient: the first samples already have the stated spread (over many seeds)."""
    t = np.arange(50) * TS
    first = np.array([Disturbance(type="gaussian", std=(1.0, 1.0), seed=s, bandwidth_hz=0.01).samples(t, TS)[0]
                      for s in range(2000)])
    assert first.std() == pytest.approx(1.0, rel=0.05)


def test_white_noise_is_unchanged_by_the_filter_option():
    t = np.arange(1000) * TS
    white = Disturbance(type="gaussian", std=(0.2, 0.2), seed=3).samples(t, TS)
    above_nyquist = Disturbance(type="gaussian", std=(0.2, 0.2), seed=3, bandwidth_hz=60.0).samples(t, TS)
    assert np.array_equal(white, above_nyquist)


@pytest.mark.parametrize("kwargs, match", [
    (dict(type="gaussian", std=(0.1, 0.1), bandwidth_hz=1e-300), "disturbance.bandwidth_hz"),
    (dict(type="gaussian", std=(1e300, 0.1)), "disturbance.std"),
    (dict(type="constant", value=(0.1,)), "disturbance.value"),
])
def test_bad_disturbances(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Disturbance(**kwargs)


def test_measurement_noise_per_state():
    noise = MeasurementNoise(std=(0.0, 0.01, 0.0, 0.5, 0.0), seed=2, states=5)
    x = noise.samples(20000)
    assert x.shape == (20000, 5) and np.all(x[:, [0, 2, 4]] == 0.0)
    assert x[:, 1].std() == pytest.approx(0.01, rel=0.05) and x[:, 3].std() == pytest.approx(0.5, rel=0.05)
    with pytest.raises(ParameterError, match="measurement_noise.std"):
        MeasurementNoise(std=(1e300, 0.0, 0.0))
