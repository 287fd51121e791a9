// Unit test of the run view's hole helpers (web/src/gaps.js): the summary line's figures and
// the bands drawn on the time plots (clipped to the visible range, at least one pixel wide).
// Run: node --test tests/web/gaps_test.mjs
import test from 'node:test';
import assert from 'node:assert/strict';
import { summarizeGaps, gapBands } from '../../web/src/gaps.js';

const answer = {
  gaps: [
    { from: 100, to: 111, missing_s: 11 },
    { from: 299, to: 301, missing_s: 2 },
    { from: 500, to: 900, missing_s: 400 },
  ],
  truncated: false,
};

test('summary: count, total and longest missing time', () => {
  assert.deepEqual(summarizeGaps(answer), { count: 3, totalMissingS: 413, longestS: 400, truncated: false });
  assert.deepEqual(summarizeGaps({ gaps: [], truncated: true }), { count: 0, totalMissingS: 0, longestS: 0, truncated: true });
  assert.deepEqual(summarizeGaps(null), { count: 0, totalMissingS: 0, longestS: 0, truncated: false });
});

test('bands are clipped to the visible range and never thinner than a pixel', () => {
  const px = (t) => t; // 1 s per pixel
  assert.deepEqual(gapBands(answer.gaps, 0, 1000, px), [[100, 11], [299, 2], [500, 400]]);
  // Zoomed into [105, 600]: the first and last holes are cut at the edges.
  assert.deepEqual(gapBands(answer.gaps, 105, 600, px), [[105, 6], [299, 2], [500, 100]]);
  // Outside the range: nothing; a hole ending at min is not visible.
  assert.deepEqual(gapBands(answer.gaps, 901, 1000, px), []);
  assert.deepEqual(gapBands(answer.gaps, 111, 299, px), []);
  // A whole day on 1000 pixels: the 2 s hole still gets a pixel.
  const day = (t) => (t / 86400) * 1000;
  const bands = gapBands(answer.gaps, 0, 86400, day);
  assert.equal(bands.length, 3);
  assert.equal(bands[1][1], 1);
  assert.deepEqual(gapBands(answer.gaps, 5, 5, px), [], 'an empty range has no bands');
});
