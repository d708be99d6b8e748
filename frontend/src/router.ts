// The dashboard's addresses, one per thing a person opens or sends to a colleague:
//   #/projects/1                                   a project: its recordings and jobs
//   #/projects/1/recordings/2/review               the loop review of a recording
//   #/projects/1/recordings/2/review/loops/17      ... with candidate 17 selected
//   #/projects/1/recordings/2/survey               the survey (targets, spans) of a recording
// Opening a view pushes its address (the browser's Back returns to the one before); moving
// through candidates replaces it, so Back leaves the review rather than replaying every step.

export type View = "review" | "survey";
export interface Route { project?: number; recording?: number; view?: View; candidate?: number }

const PATTERN = /^#\/projects\/(\d+)(?:\/recordings\/(\d+)\/(review|survey)(?:\/loops\/(\d+))?)?\/?$/;

export function parse(hash: string): Route {
  const m = PATTERN.exec(hash);
  if (!m) return {};
  const num = (s: string | undefined) => (s === undefined ? undefined : Number(s));
  return { project: num(m[1]), recording: num(m[2]), view: m[3] as View | undefined, candidate: num(m[4]) };
}

export function href(r: Route): string {
  if (r.project === undefined) return "#/";
  let h = `#/projects/${r.project}`;
  if (r.recording !== undefined && r.view) {
    h += `/recordings/${r.recording}/${r.view}`;
    if (r.view === "review" && r.candidate !== undefined) h += `/loops/${r.candidate}`;
  }
  return h;
}

let handler: (r: Route) => Promise<void> = async () => {};
let applied = "";  // the address the page shows now

/** Open the address in the bar, and every later one (Back, Forward, a link, a pasted address). */
export function startRouting(apply: (r: Route) => Promise<void>) {
  handler = apply;
  // Back over an entry pushed here fires popstate, over a typed address hashchange: either runs once
  const changed = () => { if (location.hash !== applied) run(); };
  window.addEventListener("popstate", changed);
  window.addEventListener("hashchange", changed);
  return run();
}

function run(): Promise<void> {
  applied = location.hash;
  return handler(parse(location.hash));
}

/** Go to a view: a new entry in the history, opened by the handler. */
export function go(r: Route): Promise<void> {
  const h = href(r);
  if (h === applied) return Promise.resolve();
  if (location.hash === h) return run();
  history.pushState(null, "", h);
  return run();
}

/** The page already shows it (a candidate selected): only the address follows, in place. */
export function showing(r: Route) {
  const h = href(r);
  if (h === applied) return;
  applied = h;
  history.replaceState(null, "", h);
}
