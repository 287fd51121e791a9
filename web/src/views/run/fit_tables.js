// The tables of a fit with a result: Table-1 residual statistics, model and drift coefficients
// with standard errors, the verdict checks, the Allan noise terms and the windows with the
// solver's diagnostics. Each function draws one table into its container.

import { h, clear, fmtTime, fmtDuration, fmtNum, fmtSe, fmtPct, verdictBadge, kvTable, dataTable, zoneName } from '../../dom.js';
import { fftOmegaOverSidereal } from './prepare.js';

const se = (o, k) => fmtSe(o[k], o[`${k}_se`]);

/** Every table of `fit` into el.table1, el.coeffs, el.drift, el.checks, el.allanTerms and
 *  el.windows. */
export function drawFitTables(el, fit) {
  drawTable1(el.table1, fit);
  drawCoefficients(el.coeffs, fit);
  drawDrift(el.drift, fit);
  drawChecks(el.checks, fit);
  drawAllanTerms(el.allanTerms, fit);
  drawWindows(el.windows, fit);
}

/** Table 1 of the paper: residual mean, std with its 95 % interval, max |r|, n, n effective and
 *  the limit, per axis (core/METHOD.md §5.1–5.2). */
export function drawTable1(container, fit) {
  const r = fit.residuals || {};
  const lim = (fit.verdict && fit.verdict.limits) || {};
  const axisRow = (name, a, limit) => (a ? [name, fmtNum(a.mean_arcsec, 4), fmtNum(a.std_arcsec, 4),
    Number.isFinite(a.std_ci_low_arcsec) ? `${fmtNum(a.std_ci_low_arcsec, 4)} – ${fmtNum(a.std_ci_high_arcsec, 4)}` : '—',
    fmtNum(a.max_abs_arcsec, 4), Number(a.n || 0).toLocaleString('en'),
    Number.isFinite(a.n_effective) ? Math.round(a.n_effective).toLocaleString('en') : '—',
    Number.isFinite(limit) ? fmtNum(limit, 4) : '—'] : null);
  clear(container).append(dataTable(
    ['Axis', 'mean ″', 'std ″', 'std 95 % ″', 'max |r| ″', 'n', 'n eff', 'limit ″'],
    [axisRow('inner θx', r.inner, lim.residual_std_inner_arcsec), axisRow('outer θy', r.outer, lim.residual_std_outer_arcsec)].filter(Boolean),
    'data table1'));
}

/** The model's frequency and damping and the per-axis coefficients (core/METHOD.md §2). */
export function drawCoefficients(container, fit) {
  const m = fit.model || {};
  const mi = m.inner || {}; const mo = m.outer || {};
  clear(container).append(
    kvTable([
      ['ωd (rad/s)', se(m, 'omega_d_rad_s')],
      ['ωd / ωe', se(m, 'omega_d_over_sidereal')],
      ['ω (rad/s)', Number.isFinite(m.omega_rad_s) ? se(m, 'omega_rad_s') : null],
      ['σ = ζω (1/s)', se(m, 'sigma_per_s')],
      ['ζ', se(m, 'zeta')],
      ['t₀ (start of the fit window)', `${fmtTime(m.t0_unix_s)} ${zoneName()}`],
    ].filter((row) => row[1] !== null)),
    dataTable(['', 'inner θx', '', 'outer θy'], [
      ['α0 (°)', se(mi, 'alpha0_deg'), 'β0 (°)', se(mo, 'beta0_deg')],
      ['α1 (°/h)', se(mi, 'alpha1_deg_per_h'), 'β1 (°/h)', se(mo, 'beta1_deg_per_h')],
      ['α2 (°)', se(mi, 'alpha2_deg'), 'β2 (°)', se(mo, 'beta2_deg')],
      ['φ1 (rad)', se(mi, 'phi_rad'), 'φ2 (rad)', se(mo, 'phi_rad')],
    ], 'data coeffs'),
    h('p', { class: 'muted small' }, 'θx = α₀ + α₁t + α₂e', h('sup', {}, 'σt'), ' sin(ω', h('sub', {}, 'd'), 't + φ₁), θy = β₀ + β₁t + β₂e', h('sup', {}, 'σt'), ' cos(ω', h('sub', {}, 'd'), 't + φ₂); ± standard errors under the noise model identified from the fit residuals (white, ARW, Gauss–Markov).'));
}

/** The drift coefficients (core/METHOD.md §3). */
export function drawDrift(container, fit) {
  const d = fit.drift || {};
  clear(container).append(dataTable(['', 'inner', '', 'outer'], [
    ['a0 (°/h)', se(d, 'a0_deg_per_h'), 'b0 (°/h)', se(d, 'b0_deg_per_h')],
    ['a1 (1/h)', se(d, 'a1_per_h'), 'b1 (1/h)', se(d, 'b1_per_h')],
    ['a2 (1/h)', se(d, 'a2_per_h'), 'b2 (1/h)', se(d, 'b2_per_h')],
  ], 'data drift'),
  h('p', { class: 'muted small' }, 'ωdx = a0 + a1 θx + a2 θy, ωdy = b0 + b1 θx + b2 θy.'));
}

/** The verdict's checks with their intervals and limits (core/METHOD.md §5.3). */
export function drawChecks(container, fit) {
  const checks = (fit.verdict && fit.verdict.checks) || [];
  clear(container).append(checks.length ? dataTable(['Check', 'value', '95 % interval', 'limit', 'verdict'],
    checks.map((c) => [String(c.name).replace(/_/g, ' '), fmtNum(c.value, 4),
      Number.isFinite(c.low) ? `${fmtNum(c.low, 4)} – ${fmtNum(c.high, 4)}` : '—', fmtNum(c.limit, 4), verdictBadge(c.verdict)]),
    'data checks') : h('p', { class: 'muted' }, 'No checks.'));
}

/** IEEE Std 952 noise terms fitted to the Allan variance (core/METHOD.md §7.5): value ± SE, or
 *  "not identified" with the reason as a tooltip. */
export function drawAllanTerms(container, fit) {
  const al = fit.allan || {};
  const term = (a, k) => (Number.isFinite(a[k]) ? fmtSe(a[k], a[`${k}_se`])
    : h('span', { class: 'muted', title: a[`${k}_reason`] || '' }, 'not identified'));
  const terms = ['inner', 'outer'].filter((k) => al[k]).map((k) => [k,
    term(al[k], 'quantisation_arcsec'), term(al[k], 'arw_deg_per_sqrt_h'),
    Number.isFinite(al[k].bias_instability_deg_per_h)
      ? `${fmtSe(al[k].bias_instability_deg_per_h, al[k].bias_instability_deg_per_h_se)} (τ ${fmtNum(al[k].bias_instability_tau_s, 3)} s)`
      : term(al[k], 'bias_instability_deg_per_h'),
    term(al[k], 'rrw_deg_per_h_per_sqrt_h'), term(al[k], 'rate_ramp_deg_per_h2')]);
  clear(container).append(terms.length ? dataTable(['axis', 'Q (″)', 'ARW (°/√h)', 'bias instability (°/h)', 'RRW ((°/h)/√h)', 'ramp (°/h²)'], terms, 'data small') : null);
}

/** The fit and evaluation windows (span, samples, coverage, gaps) and the solver's diagnostics,
 *  with the FFT frequency estimate in units of ωe. */
export function drawWindows(container, fit) {
  const w = fit.windows || {};
  const wrow = (name, x) => (x ? [name, `${fmtTime(x.from, { seconds: false })} – ${fmtTime(x.to, { seconds: false })}`,
    Number(x.samples || 0).toLocaleString('en'), fmtPct(x.coverage),
    Number.isFinite(x.gap_count) ? String(x.gap_count) : '—', fmtDuration(x.longest_gap_s)] : null);
  const dg = fit.diagnostics || {};
  const fft = fftOmegaOverSidereal(dg);
  clear(container).append(
    dataTable(['window', zoneName(), 'samples', 'coverage', 'gaps', 'longest gap'], [wrow('fit', w.fit), wrow('eval', w.eval)].filter(Boolean), 'data small'),
    kvTable([
      ['Converged', dg.converged === undefined ? '—' : (dg.converged ? `yes, ${dg.iterations} iterations` : 'no')],
      ['Start', dg.initialisation || '—'],
      ['Condition number', fmtNum(dg.condition_number, 4)],
      ['FFT ωd / ωe', fft === null ? '—' : fmtNum(fft, 6)],
      ['Software', fit.software ? `${fit.software.name} ${fit.software.version}` : '—'],
    ]));
}
