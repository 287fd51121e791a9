// The pure parts of the compare page (views/compare.js): the selection in the URL, one colour
// and label per member, the overlay tables of the plots and the rows of the coefficient table
// with deltas (GET api/v1/compare, core/METHOD.md §11). No DOM, no uPlot, so node can test
// them (tests/web/compare_test.mjs).

/** One colour per member, in member order (the first two are the run page's θx and θy). */
export const MEMBER_COLORS = ['#1f6fb4', '#d9480f', '#2f9e44', '#7048e8', '#c2255c', '#0c8599', '#e67700', '#343a40'];

export const MAX_MEMBERS = 8; // server/api/include/api/compare.h kCompareMaxMembers
export const MIN_MEMBERS = 2;

/** Display names of the coefficient keys of the table. */
export const COEFFICIENT_LABELS = {
  a0_deg_per_h: 'a0',
  a1_per_h: 'a1',
  a2_per_h: 'a2',
  b0_deg_per_h: 'b0',
  b1_per_h: 'b1',
  b2_per_h: 'b2',
  omega_d_rad_s: 'ωd',
  residual_std_inner_arcsec: 'residual std inner (θx)',
  residual_std_outer_arcsec: 'residual std outer (θy)',
};

const UNITS = { 'deg/h': '°/h', arcsec: '″' };

/** The unit as shown: °/h, ″, 1/h, rad/s. */
export function unitText(unit) {
  return UNITS[unit] || unit || '';
}

const splitList = (s) => (s || '').split(',').map((x) => x.trim()).filter(Boolean);

/** The members asked for in the page's query: {runs: ['12', …], gyros: ['ESG-1', …]}. Run ids
 *  that are not positive integers are dropped (the server would refuse them). */
export function parseSelection(query) {
  return {
    runs: splitList(query.get('runs')).filter((r) => /^[1-9]\d*$/.test(r)),
    gyros: splitList(query.get('gyros')),
  };
}

/** The hash of the compare page for run ids (and serials): '#/compare?runs=12,13'. */
export function compareHash({ runs = [], gyros = [] }) {
  const q = [];
  if (runs.length) q.push(`runs=${runs.map(String).join(',')}`);
  if (gyros.length) q.push(`gyros=${gyros.map(encodeURIComponent).join(',')}`);
  return `#/compare${q.length ? `?${q.join('&')}` : ''}`;
}

/** A member's legend label: '#12 ESG-0101'. */
export function memberLabel(m) {
  return `#${m.run_id} ${m.gyro && m.gyro.serial ? m.gyro.serial : ''}`.trim();
}

/** The member's colour by its position. */
export function memberColor(i) {
  return MEMBER_COLORS[i % MEMBER_COLORS.length];
}

/** [[x, y]] per member for uPlot.join: the angle `axis` ('theta_x' | 'theta_y') over hours
 *  since the run's start; an empty table for a member without samples. */
export function angleTables(members, axis) {
  return members.map((m) => {
    const a = m.angles || {};
    return [a.t_h || [], a[axis] || []];
  });
}

/** [[x, y]] per member: the day-3 residuals of `axis` ('inner_arcsec' | 'outer_arcsec') over
 *  hours since the run's start; empty for a member without a fit. */
export function residualTables(members, axis) {
  return members.map((m) => {
    const r = m.residuals || {};
    return [r.t_h || [], r[axis] || []];
  });
}

/** Allan curves of one axis ('inner' | 'outer'), one per member that has one, in its colour
 *  with its interval as a band (plots.js allanPlot). */
export function allanCurves(members, axis) {
  const curves = [];
  members.forEach((m, i) => {
    const a = m.allan && m.allan[axis];
    if (!a || !Array.isArray(a.points) || !a.points.length) return;
    curves.push({ label: memberLabel(m), color: memberColor(i), points: a.points, band: true, confidence: a.confidence });
  });
  return curves;
}

/** True when |z| > 2: the member differs from the reference by more than twice the combined
 *  in-run SE. */
export function zStands(z) {
  return Number.isFinite(z) && Math.abs(z) > 2;
}

/** Rows of the coefficient table: [{key, label, unit, cells: [{run_id, value, se, delta,
 *  delta_se, z, p}]}] in the answer's order, the reference first in each row. */
export function deltaRows(table) {
  return (table || []).map((row) => ({
    key: row.key,
    label: COEFFICIENT_LABELS[row.key] || row.key,
    unit: unitText(row.unit),
    cells: row.members || [],
  }));
}
