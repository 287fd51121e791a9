// The debug object the end-to-end test reads (window.__dashboard): the current route, what
// each plot holds, the live stream's state and any error the page showed.

export const dbg = {
  route: '',
  view: '',
  ready: false, // the current view finished its first load
  plots: {},
  live: null,
  errors: [],
};

window.__dashboard = dbg;
