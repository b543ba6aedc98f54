"""sim_core.peaks is scipy.signal.find_peaks(x, prominence=p) without its 1 s import:
the same indices, on traces that exercise every branch of scipy's definition."""
import numpy as np
import pytest
from scipy.signal import find_peaks as scipy_find_peaks

from sim_core.peaks import find_peaks, prominences, local_maxima


def _traces():
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 1.0, 2000)
    yield "decaying ring + noise", np.exp(-3 * t) * np.sin(2 * np.pi * 9 * t) + 0.01 * rng.standard_normal(t.size)
    yield "white noise", rng.standard_normal(500)
    # quantised: flat tops (plateaus) of every length, also at the ends of the trace
    yield "quantised ring", np.round(4 * np.sin(2 * np.pi * 3 * t) + rng.standard_normal(t.size), 0)
    yield "plateau at both ends", np.array([3, 3, 1, 2, 2, 2, 1, 5, 0, 4, 4], dtype=float)
    yield "monotone", np.arange(50, dtype=float)
    yield "constant", np.ones(20)
    yield "short", np.array([0.0, 1.0])
    yield "equal neighbours of a peak's bases", np.array([0, 2, 0, 2, 0, 3, 1, 3, 0], dtype=float)


@pytest.mark.parametrize("name,x", list(_traces()), ids=[n for n, _ in _traces()])
@pytest.mark.parametrize("rel", [0.0, 0.02, 0.3, 2.0])
def test_same_peaks_as_scipy(name, x, rel):
    p = rel * (float(np.ptp(x)) or 1.0)
    want, props = scipy_find_peaks(x, prominence=p)
    got = find_peaks(x, prominence=p)
    np.testing.assert_array_equal(got, want, err_msg=name)
    np.testing.assert_array_equal(local_maxima(x), scipy_find_peaks(x)[0], err_msg=name)
    if got.size:
        np.testing.assert_allclose(prominences(x, got), props["prominences"], rtol=0, atol=0, err_msg=name)


def test_driveline_simulate_does_not_import_scipy_signal():
    """The cold-start cost this module exists to avoid: `driveline simulate --json`
    (its summary reads ring frequencies and transducer readings off the traces) must not
    import scipy.signal."""
    import subprocess
    import sys
    code = ("import sys, io, contextlib\nfrom sim_core.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    rc = main(['simulate', '--json', '--integrator', 'fast', '--duration', '1.2'])\n"
            "print(rc, 'scipy.signal' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "0 False", out.stdout + out.stderr
