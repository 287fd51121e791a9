#!/usr/bin/python3
"""NumPy/SciPy baseline for servodrift's speed targets.

The same computations as the C++ benchmarks, written the way a careful
NumPy/SciPy user would, to put servodrift's figures in context:

(a) refined fit of a 24 h window (core/METHOD.md §2): variable projection, one ωd
    and one σ shared by both axes. scipy.optimize.least_squares ("lm", i.e.
    MINPACK, finite-difference Jacobian) on the 2 nonlinear parameters
    (ωd/ωe, σ·1 day), started at the sidereal rate with σ = 0; inside the
    residual function the 4 linear parameters per axis (offset, trend, the
    sin and cos amplitudes of e^{σt}·(sin, cos) ωd t) are solved by
    numpy.linalg.lstsq, both axes at once (two right-hand sides; unweighted).
    Data: the paper's model form (α, β of the paper's Table 1, φ1 = φ2 = 0.3,
    ωd = ωe, 2″ / 7.45″ white noise), as in tests/bench/fit_bench.cc,
    generated outside the timing, at 1 Hz and 10 Hz.
(b) `servodrift fit FILE` equivalent: read a 3-day CSV (header
    t,theta_x,theta_y) with np.loadtxt (NumPy ≥ 1.23's C parser: the fastest
    numpy-only reader measured here, ~3× faster than
    np.fromstring(text.replace("\\n", ","), sep=",") and far faster than
    np.genfromtxt), fit day 2 as in (a), extrapolate over day 3 and take the
    residuals' mean and std in arcsec. servodrift fit does more (standard
    errors, drift coefficients, Allan deviation, verdict), so the comparison
    flatters SciPy. Interpreter start-up and imports are not timed.

Prints one JSON object per line, timings as the median of --repeats runs:
median_s wall-clock, cpu_median_s this process's CPU time (the fairer figure
on a busy machine).
Uses only Debian 12's python3-numpy and python3-scipy.
"""

import argparse
import json
import statistics
import sys
import time

import numpy as np
from scipy.optimize import least_squares

EARTH_RATE = 7.2921150e-5  # rad/s
DAY = 86400.0
ARCSEC_PER_DEG = 3600.0

# The paper's fitted values.
PAPER = dict(alpha0=-0.4109, alpha1=-0.0082, alpha2=1.9897, phi1=0.3,
             beta0=-1.9288, beta1=-0.0066, beta2=1.8576, phi2=0.3)


def model_form(rate_hz, days=1.0, noise_x=2.0, noise_y=7.45, seed=1):
    """The paper's θ(t) sampled at rate_hz, t from 0, angles in degrees."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(days * DAY * rate_hz))) / rate_hz
    p = PAPER
    th = t / 3600.0
    x = p["alpha0"] + p["alpha1"] * th + p["alpha2"] * np.sin(EARTH_RATE * t + p["phi1"])
    y = p["beta0"] + p["beta1"] * th + p["beta2"] * np.cos(EARTH_RATE * t + p["phi2"])
    x += rng.standard_normal(t.size) * noise_x / ARCSEC_PER_DEG
    y += rng.standard_normal(t.size) * noise_y / ARCSEC_PER_DEG
    return t, x, y


def design(t, p):
    """Regressors 1, t[h], e^{σt} sin ωd t, e^{σt} cos ωd t for p = (ωd/ωe, σ·day)."""
    w = p[0] * EARTH_RATE
    s = p[1] / DAY
    e = np.exp(s * t)
    X = np.empty((t.size, 4))
    X[:, 0] = 1.0
    X[:, 1] = t / 3600.0
    X[:, 2] = e * np.sin(w * t)
    X[:, 3] = e * np.cos(w * t)
    return X


def refined_fit(t, x, y):
    """Variable-projection fit; t in s from the window start, angles in degrees."""
    Y = np.column_stack([x, y])

    def residuals(p):
        X = design(t, p)
        coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
        return (Y - X @ coef).ravel(order="F")

    sol = least_squares(residuals, x0=[1.0, 0.0], method="lm")
    X = design(t, sol.x)
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    return dict(p=sol.x, coef=coef, nfev=int(sol.nfev), success=bool(sol.success))


def predict(fit, t):
    return design(t, fit["p"]) @ fit["coef"]


def timed(fn, repeats):
    """Median wall time, the wall times, median CPU time (this process), last result."""
    runs, cpus, out = [], [], None
    for _ in range(repeats):
        start, cstart = time.perf_counter(), time.process_time()
        out = fn()
        runs.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cstart)
    return statistics.median(runs), runs, statistics.median(cpus), out


def emit(obj):
    print(json.dumps(obj), flush=True)


def bench_fit(rate_hz, repeats):
    t, x, y = model_form(rate_hz)
    med, runs, cpu, fit = timed(lambda: refined_fit(t, x, y), repeats)
    rms = np.sqrt(np.mean((np.column_stack([x, y]) - predict(fit, t)) ** 2, axis=0))
    emit(dict(bench=f"scipy_refined_fit_24h_{rate_hz:g}hz", median_s=med, runs_s=runs,
              cpu_median_s=cpu, samples=int(t.size), nfev=fit["nfev"], success=fit["success"],
              omega_d_rel_err=float(fit["p"][0] - 1.0),
              rms_arcsec=[float(v * ARCSEC_PER_DEG) for v in rms]))


def load_csv(path):
    with open(path, "r", encoding="ascii") as f:
        header = [c.strip() for c in f.readline().split(",")]
    cols = [header.index(c) for c in ("t", "theta_x", "theta_y")]
    a = np.loadtxt(path, delimiter=",", skiprows=1, usecols=cols, ndmin=2)
    return a[:, 0], a[:, 1], a[:, 2]


def fit_file(path, warmup_h=24.0, fit_h=24.0, eval_h=24.0):
    t, x, y = load_csv(path)
    t_load, c_load = time.perf_counter(), time.process_time()
    t_first = t[0]
    f0, f1 = t_first + warmup_h * 3600, t_first + (warmup_h + fit_h) * 3600
    e1 = f1 + eval_h * 3600
    fw = (t >= f0) & (t < f1)
    ew = (t >= f1) & (t < e1)
    fit = refined_fit(t[fw] - f0, x[fw], y[fw])
    r = (np.column_stack([x[ew], y[ew]]) - predict(fit, t[ew] - f0)) * ARCSEC_PER_DEG
    return dict(rows=int(t.size), t_load=t_load, c_load=c_load, mean=r.mean(axis=0), std=r.std(axis=0, ddof=1),
                fit=fit)


def bench_file(path, repeats):
    loads, load_cpus, totals, cpus, out = [], [], [], [], None
    for _ in range(repeats):
        start, cstart = time.perf_counter(), time.process_time()
        out = fit_file(path)
        end, cend = time.perf_counter(), time.process_time()
        loads.append(out["t_load"] - start)
        load_cpus.append(out["c_load"] - cstart)
        totals.append(end - start)
        cpus.append(cend - cstart)
    emit(dict(bench="numpy_csv_load", reader="np.loadtxt", file=path, rows=out["rows"],
              median_s=statistics.median(loads), runs_s=loads,
              cpu_median_s=statistics.median(load_cpus)))
    emit(dict(bench="scipy_fit_file", file=path, rows=out["rows"],
              median_s=statistics.median(totals), runs_s=totals,
              cpu_median_s=statistics.median(cpus), nfev=out["fit"]["nfev"],
              omega_d_rad_s=float(out["fit"]["p"][0] * EARTH_RATE),
              residual_mean_arcsec=[float(v) for v in out["mean"]],
              residual_std_arcsec=[float(v) for v in out["std"]]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--csv", action="append", default=[],
                    help="3-day CSV for the end-to-end benchmark (b); repeatable")
    ap.add_argument("--rates", default="1,10", help="rates (Hz) for the fit benchmark (a)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    emit(dict(bench="environment", python=sys.version.split()[0], numpy=np.__version__,
              scipy=__import__("scipy").__version__))
    for rate in (float(r) for r in args.rates.split(",") if r):
        bench_fit(rate, args.repeats)
    for path in args.csv:
        bench_file(path, args.repeats)


if __name__ == "__main__":
    main()
