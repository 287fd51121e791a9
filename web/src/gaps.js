// The holes of a run (GET api/v1/runs/ID/gaps) for the run view: a summary line and the
// shaded bands drawn on the time plots. Pure functions (no DOM, no uPlot), so node can test them.

/** Count, total missing seconds and longest hole of a gaps answer
 *  {gaps: [{from, to, missing_s}], truncated}. */
export function summarizeGaps(answer) {
  const gaps = (answer && answer.gaps) || [];
  let total = 0;
  let longest = 0;
  for (const g of gaps) {
    const m = Number.isFinite(g.missing_s) ? g.missing_s : g.to - g.from;
    total += m;
    longest = Math.max(longest, m);
  }
  return { count: gaps.length, totalMissingS: total, longestS: longest, truncated: !!(answer && answer.truncated) };
}

/** Pixel bands [x0, width] for the holes inside the visible x range [min, max] (Unix s), given
 *  valToPx (seconds → canvas pixels). Every visible hole gets at least minPx pixels, so a short
 *  hole in a long run still shows. */
export function gapBands(gaps, min, max, valToPx, minPx = 1) {
  const out = [];
  if (!gaps || !(max > min)) return out;
  for (const g of gaps) {
    if (!(g.to > min) || !(g.from < max)) continue;
    const x0 = valToPx(Math.max(g.from, min));
    const x1 = valToPx(Math.min(g.to, max));
    out.push([x0, Math.max(minPx, x1 - x0)]);
  }
  return out;
}
