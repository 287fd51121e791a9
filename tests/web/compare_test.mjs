// Unit test of the compare page's pure parts (web/src/compare_data.js): the selection in the
// URL, member colours and labels, the overlay tables and the coefficient-table rows.
// Run: node --test tests/web/compare_test.mjs
import test from 'node:test';
import assert from 'node:assert/strict';
import {
  parseSelection, compareHash, memberLabel, memberColor, angleTables, residualTables, allanCurves, deltaRows, zStands,
  MEMBER_COLORS, MAX_MEMBERS, unitText,
} from '../../web/src/compare_data.js';

test('selection: run ids and serials from the query; bad ids dropped; the hash round-trips', () => {
  const s = parseSelection(new URLSearchParams('runs=12, 13,x,0,,7&gyros=ESG-1,ESG/2'));
  assert.deepEqual(s, { runs: ['12', '13', '7'], gyros: ['ESG-1', 'ESG/2'] });
  assert.equal(compareHash({ runs: [12, 13] }), '#/compare?runs=12,13');
  assert.equal(compareHash({ runs: [], gyros: ['ESG/2', 'A B'] }), '#/compare?gyros=ESG%2F2,A%20B');
  assert.equal(compareHash({}), '#/compare');
  const back = parseSelection(new URLSearchParams(compareHash({ runs: [3], gyros: ['ESG/2'] }).split('?')[1]));
  assert.deepEqual(back, { runs: ['3'], gyros: ['ESG/2'] });
});

test('members: one distinct colour each up to the limit, labelled by run and serial', () => {
  assert.equal(new Set(MEMBER_COLORS.slice(0, MAX_MEMBERS)).size, MAX_MEMBERS);
  assert.equal(memberColor(0), '#1f6fb4');
  assert.equal(memberColor(MAX_MEMBERS), memberColor(0));
  assert.equal(memberLabel({ run_id: 12, gyro: { serial: 'ESG-0101' } }), '#12 ESG-0101');
  assert.equal(unitText('deg/h'), '°/h');
  assert.equal(unitText('1/h'), '1/h');
});

const members = [
  { run_id: 1, gyro: { serial: 'A' }, angles: { t_h: [0, 1], theta_x: [0.5, 0.6], theta_y: [2, 2.1] },
    residuals: { t_h: [48, 49], inner_arcsec: [1, -1], outer_arcsec: [2, -2] },
    allan: { inner: { confidence: 0.95, points: [{ tau_s: 60, adev_deg_per_h: 0.01, ci_low: 0.008, ci_high: 0.012 }] }, outer: null } },
  { run_id: 2, gyro: { serial: 'B' }, angles: { t_h: [0.5], theta_x: [0.7], theta_y: [2.2] }, residuals: null, allan: null },
];

test('overlay tables: one [x, y] per member, empty for a member without the series', () => {
  assert.deepEqual(angleTables(members, 'theta_x'), [[[0, 1], [0.5, 0.6]], [[0.5], [0.7]]]);
  assert.deepEqual(angleTables(members, 'theta_y')[1], [[0.5], [2.2]]);
  assert.deepEqual(residualTables(members, 'outer_arcsec'), [[[48, 49], [2, -2]], [[], []]]);
});

test('Allan curves: members with a curve on that axis, in their own colour, with a band', () => {
  const inner = allanCurves(members, 'inner');
  assert.equal(inner.length, 1);
  assert.equal(inner[0].label, '#1 A');
  assert.equal(inner[0].color, memberColor(0));
  assert.equal(inner[0].band, true);
  assert.equal(inner[0].confidence, 0.95);
  assert.deepEqual(allanCurves(members, 'outer'), []);
});

test('table rows: labels and units, cells in member order; |z| > 2 stands out', () => {
  const rows = deltaRows([{ key: 'a0_deg_per_h', unit: 'deg/h', members: [{ run_id: 1, value: 0.05 }, { run_id: 2, value: 0.09, z: 0.8 }] },
    { key: 'omega_d_rad_s', unit: 'rad/s', members: [] }]);
  assert.equal(rows[0].label, 'a0');
  assert.equal(rows[0].unit, '°/h');
  assert.deepEqual(rows[0].cells.map((c) => c.run_id), [1, 2]);
  assert.equal(rows[1].label, 'ωd');
  assert.deepEqual(deltaRows(undefined), []);
  assert.equal(zStands(0.8), false);
  assert.equal(zStands(-2.5), true);
  assert.equal(zStands(null), false);
});
