// ftsmc-studio web page: vanilla JS, no build step.
// The form builds a request (design fields + "simulation"), the API answers, the page renders.
'use strict';

const $ = (sel, root = document) => root.querySelector(sel);
const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));
const form = $('#form');

let examples = [];
let base = {};          // the preset's request: members the form does not edit are kept
let lastResult = null;  // the last result document (for the JSON download)
let shownDesign = null; // {report, label} of the design on screen
let pinnedDesign = null; // {report, label} kept for the side-by-side comparison
let jsonUrl = null;

const UNCERTAINTY = ['none', 'sinusoidal', 'random_constant', 'random_piecewise', 'adversarial'];
const DISTURBANCE = ['none', 'sinusoidal', 'random', 'adversarial'];
const COLORS = ['#1f77b4', '#d62728', '#2ca02c', '#ff7f0e', '#9467bd', '#8c564b', '#e377c2', '#17becf', '#7f7f7f', '#bcbd22'];
const DASHES = [[], [6, 3], [2, 3], [8, 3, 2, 3], [1, 2]];

// ---------------------------------------------------------------------------------------
// Small helpers

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

function fmt(v, digits = 4) {
  if (v === null || v === undefined) return '—';
  if (typeof v === 'boolean') return v ? 'yes' : 'no';
  if (typeof v !== 'number') return String(v);
  if (!Number.isFinite(v)) return String(v);
  if (v === 0) return '0';
  const a = Math.abs(v);
  if (a >= 1e5 || a < 1e-3) return v.toExponential(digits - 1);
  return Number(v.toPrecision(digits)).toString();
}

function field(name) { return form.elements.namedItem(name); }
function val(name) { const f = field(name); return f ? f.value.trim() : ''; }
function setVal(name, v) {
  const f = field(name);
  if (!f) return;
  if (f.type === 'checkbox') f.checked = !!v;
  else f.value = v === undefined || v === null ? '' : v;
}

function matrixText(m) {
  if (m === undefined || m === null) return '';
  if (typeof m === 'string') return m;
  if (typeof m === 'number') return String(m);
  if (Array.isArray(m)) return '[' + m.map(r => (Array.isArray(r) ? r : [r]).map(x => fmt(x, 6)).join(' ')).join('; ') + ']';
  return JSON.stringify(m);
}

// A matrix text area: JSON nested arrays (or a number) are sent as JSON, anything else as the
// MATLAB-style string the server parses (its error names the position).
function matrixValue(text) {
  const t = text.trim();
  if (t === '') return undefined;
  if (t.startsWith('[[') || /^-?\d+(\.\d+)?([eE][-+]?\d+)?$/.test(t)) {
    try { return JSON.parse(t); } catch (_) { /* fall through: send the text */ }
  }
  return t;
}

// A number input: empty → undefined; not a number → the raw string (the server says why).
function numberValue(text) {
  const t = text.trim();
  if (t === '') return undefined;
  const v = Number(t);
  return Number.isFinite(v) ? v : t;
}

function vectorValue(text) {
  const t = text.trim();
  if (t === '') return undefined;
  if (t.startsWith('[')) {
    try { return JSON.parse(t); } catch (_) { return t; }
  }
  return t.split(/[\s,;]+/).filter(Boolean).map(s => (Number.isFinite(Number(s)) ? Number(s) : s));
}

function setOrDelete(obj, key, v) {
  if (v === undefined) delete obj[key]; else obj[key] = v;
}

// ---------------------------------------------------------------------------------------
// Form ⇄ request

function scenarioRow(s = {}) {
  const sel = (opts, v) => {
    const e = el('select');
    for (const o of opts) e.append(el('option', { value: o, text: o }));
    e.value = opts.includes(v) ? v : 'none';
    return e;
  };
  const tr = el('tr');
  const u = sel(UNCERTAINTY, s.uncertainty);
  u.className = 'sc-uncertainty';
  const d = sel(DISTURBANCE, s.disturbance);
  d.className = 'sc-disturbance';
  const seed = el('input', { type: 'text', inputmode: 'numeric', class: 'sc-seed', value: s.seed ?? 0 });
  const rm = el('button', { type: 'button', class: 'small', title: 'remove' }, '×');
  rm.addEventListener('click', () => { tr.remove(); updatePreview(); });
  tr.dataset.extra = JSON.stringify(Object.fromEntries(Object.entries(s).filter(([k]) => !['uncertainty', 'disturbance', 'seed'].includes(k))));
  tr.append(el('td', {}, u), el('td', {}, d), el('td', {}, seed), el('td', {}, rm));
  return tr;
}

function fillForm(req) {
  base = JSON.parse(JSON.stringify(req || {}));
  const p = base.plant || {};
  for (const k of ['A', 'Ad', 'B', 'C', 'D', 'E', 'Dd', 'Ed']) setVal('plant.' + k, matrixText(p[k]));
  setVal('plant.k_xi', p.k_xi ?? 0);
  setVal('plant.k_m', p.k_m ?? 0);
  setVal('plant.delay.max', p.delay?.max ?? '');
  setVal('plant.delay.rate_bound', p.delay?.rate_bound ?? 0);

  const s = base.surface || { route: 'output' };
  setVal('surface.route', s.route || 'output');
  setVal('surface.objective', s.objective || 'balanced');
  setVal('surface.restarts', s.restarts ?? '');
  setVal('surface.seed', s.seed ?? '');
  setVal('surface.eigenvalues', s.eigenvalues ? JSON.stringify(s.eigenvalues) : '');
  setVal('surface.F', matrixText(s.F));

  const c = base.constants || {};
  const defaults = { alpha: 0.5, beta: 1.2, epsilon: 1.5, mu1: 1.1, mu2: 1.1, gamma: 10, e0: 1, margin: 0.2 };
  for (const k of Object.keys(defaults)) setVal('constants.' + k, c[k] ?? defaults[k]);
  setVal('case', base.case || 'auto');
  setVal('gain_rule', base.gain_rule || 'derived');

  const sim = base.simulation || {};
  setVal('simulation.horizon', sim.horizon ?? 5);
  setVal('simulation.step', sim.step ?? 0.001);
  setVal('simulation.controller', sim.controller || 'ftsmc');
  setVal('simulation.delta', sim.delta ?? 0);
  setVal('simulation.history.x0', (sim.history?.x0 || []).join(', '));
  setVal('simulation.observer_guess', (sim.observer_guess || []).join(', '));
  const d = sim.delay;
  setVal('simulation.delay.kind', d ? d.kind : 'default');
  setVal('simulation.delay.d', d?.d ?? '');
  setVal('simulation.delay.d0', d?.d0 ?? '');
  setVal('simulation.delay.amplitude', d?.amplitude ?? '');
  setVal('simulation.delay.omega', d?.omega ?? '');
  const tbody = $('#scenarios');
  tbody.replaceChildren();
  for (const sc of (sim.scenarios && sim.scenarios.length ? sim.scenarios : [{}])) tbody.append(scenarioRow(sc));
  const mc = sim.monte_carlo;
  setVal('simulation.monte_carlo.runs', mc?.runs ?? 0);
  setVal('simulation.monte_carlo.seed', mc?.seed ?? 0);
  setVal('simulation.monte_carlo.x0_spread', mc?.x0_spread ?? 0);
  setVal('simulation.sample_period', sim.sample_period ?? '');
  setVal('simulation.allow_invalid_design', !!sim.allow_invalid_design);
  syncVisibility();
  clearErrors();
  updatePreview();
}

function buildDesign() {
  const req = JSON.parse(JSON.stringify(base));
  delete req.simulation;
  const plant = Object.assign({}, req.plant || {});
  for (const k of ['A', 'Ad', 'B', 'C', 'D', 'E', 'Dd', 'Ed']) setOrDelete(plant, k, matrixValue(val('plant.' + k)));
  setOrDelete(plant, 'k_xi', numberValue(val('plant.k_xi')));
  setOrDelete(plant, 'k_m', numberValue(val('plant.k_m')));
  plant.delay = {};
  setOrDelete(plant.delay, 'max', numberValue(val('plant.delay.max')));
  setOrDelete(plant.delay, 'rate_bound', numberValue(val('plant.delay.rate_bound')));
  req.plant = plant;

  const route = val('surface.route');
  if (route === 'output') {
    req.surface = { route };
    setOrDelete(req.surface, 'objective', val('surface.objective') || undefined);
    setOrDelete(req.surface, 'restarts', numberValue(val('surface.restarts')));
    setOrDelete(req.surface, 'seed', numberValue(val('surface.seed')));
  } else if (route === 'eigenstructure') {
    req.surface = { route, eigenvalues: vectorValue(val('surface.eigenvalues')) ?? [] };
  } else {
    req.surface = { route, F: matrixValue(val('surface.F')) ?? '' };
  }
  req.constants = {};
  for (const k of ['alpha', 'beta', 'epsilon', 'mu1', 'mu2', 'gamma', 'e0', 'margin']) setOrDelete(req.constants, k, numberValue(val('constants.' + k)));
  req.case = val('case');
  req.gain_rule = val('gain_rule');
  return req;
}

function buildSimulation() {
  const sim = JSON.parse(JSON.stringify(base.simulation || {}));
  setOrDelete(sim, 'horizon', numberValue(val('simulation.horizon')));
  setOrDelete(sim, 'step', numberValue(val('simulation.step')));
  sim.controller = val('simulation.controller');
  setOrDelete(sim, 'delta', numberValue(val('simulation.delta')));
  sim.history = Object.assign({}, sim.history || {});
  setOrDelete(sim.history, 'x0', vectorValue(val('simulation.history.x0')));
  setOrDelete(sim, 'observer_guess', vectorValue(val('simulation.observer_guess')));
  const kind = val('simulation.delay.kind');
  if (kind === 'default') delete sim.delay;
  else if (kind === 'constant') sim.delay = { kind, d: numberValue(val('simulation.delay.d')) };
  else sim.delay = { kind, d0: numberValue(val('simulation.delay.d0')), amplitude: numberValue(val('simulation.delay.amplitude')), omega: numberValue(val('simulation.delay.omega')) };
  sim.scenarios = $$('#scenarios tr').map(tr => {
    const extra = JSON.parse(tr.dataset.extra || '{}');
    return Object.assign(extra, {
      uncertainty: $('.sc-uncertainty', tr).value,
      disturbance: $('.sc-disturbance', tr).value,
      seed: numberValue($('.sc-seed', tr).value) ?? 0,
    });
  });
  const runs = numberValue(val('simulation.monte_carlo.runs'));
  if (!runs) delete sim.monte_carlo;
  else sim.monte_carlo = { runs, seed: numberValue(val('simulation.monte_carlo.seed')) ?? 0, x0_spread: numberValue(val('simulation.monte_carlo.x0_spread')) ?? 0 };
  setOrDelete(sim, 'sample_period', numberValue(val('simulation.sample_period')));
  sim.allow_invalid_design = field('simulation.allow_invalid_design').checked;
  return sim;
}

function buildRequest() {
  const req = buildDesign();
  req.simulation = buildSimulation();
  return req;
}

function updatePreview() {
  try { $('#request-json').textContent = JSON.stringify(buildRequest(), null, 2); } catch (e) { $('#request-json').textContent = String(e); }
}

function syncVisibility() {
  const route = val('surface.route');
  for (const d of $$('.route')) d.hidden = !d.classList.contains('route-' + route);
  const kind = val('simulation.delay.kind');
  for (const d of $$('.delay')) d.hidden = !d.classList.contains('delay-' + kind);
}

// ---------------------------------------------------------------------------------------
// Errors next to their fields

// Each form shows its own errors: the design form (`#form`, box `#form-error`) and the delay
// analysis (`#delay-form`, box `#delay-error`).
function clearErrors(scope = form, box = $('#form-error')) {
  for (const e of $$('.field-error.generated', scope)) e.remove();
  for (const e of $$('.field-error', scope)) e.textContent = '';
  for (const e of $$('.has-error', scope)) e.classList.remove('has-error');
  box.hidden = true;
  box.textContent = '';
}

// Find the element for a JSON path: exact, then ever shorter prefixes
// ("simulation.scenarios[1].seed" → "simulation.scenarios[1]" → "simulation.scenarios" …).
function targetFor(path, scope = form) {
  let p = path;
  while (p) {
    const slot = $(`[data-error-for="${CSS.escape(p)}"]`, scope);
    if (slot) return { slot };
    const host = $(`[data-field="${CSS.escape(p)}"]`, scope);
    if (host) return { host };
    const cut = Math.max(p.lastIndexOf('.'), p.lastIndexOf('['));
    p = cut > 0 ? p.slice(0, cut) : '';
  }
  return null;
}

function showProblem(problem, scope = form, box = $('#form-error')) {
  clearErrors(scope, box);
  const detail = problem.detail || problem.title || 'request failed';
  const target = problem.field ? targetFor(problem.field, scope) : null;
  if (target) {
    let slot = target.slot;
    if (!slot) {
      slot = el('span', { class: 'field-error generated' });
      target.host.append(slot);
      target.host.classList.add('has-error');
    }
    slot.textContent = detail;
    slot.closest('label, fieldset, div')?.classList.add('has-error');
    slot.scrollIntoView({ block: 'center', behavior: 'smooth' });
  } else {
    box.textContent = `${problem.title || 'Error'} (${problem.status || '?'}): ${detail}`;
    box.hidden = false;
  }
}

// ---------------------------------------------------------------------------------------
// API calls

// The token (a studio served beyond loopback; README "Sharing the studio"): a `?token=` in the
// address is taken once into sessionStorage and removed from the address bar (so it is not
// bookmarked, shared or sent as a Referer); every API call then sends it as a Bearer header.
const TOKEN_KEY = 'ftsmc-studio-token';
function takeTokenFromAddress() {
  const u = new URL(window.location.href);
  const t = u.searchParams.get('token');
  if (t === null) return;
  if (t.trim()) sessionStorage.setItem(TOKEN_KEY, t.trim());
  u.searchParams.delete('token');
  history.replaceState(history.state, '', u.pathname + u.search + u.hash);
}
function sessionToken() { return sessionStorage.getItem(TOKEN_KEY); }

// A 401: ask for the token (the page's shell is public, the API is not).
function askForToken(detail) {
  const box = $('#token-form');
  if (!box) return;
  $('#token-detail').textContent = detail || 'This studio needs a token.';
  box.hidden = false;
}

async function api(method, path, body) {
  const opts = { method, headers: {} };
  const token = sessionToken();
  if (token) opts.headers.Authorization = `Bearer ${token}`;
  if (body !== undefined) {
    opts.headers['Content-Type'] = 'application/json';
    opts.body = JSON.stringify(body);
  }
  let res;
  try {
    res = await fetch(path, opts);
  } catch (e) {
    throw { title: 'Network error', status: 0, detail: String(e) };
  }
  const text = await res.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (_) { data = null; }
  if (res.status === 401) askForToken(data?.detail);
  if (!res.ok) throw (data && data.detail) ? data : { title: res.statusText, status: res.status, detail: text };
  return data;
}

function busy(on) {
  for (const b of $$('.actions button')) b.disabled = on;
  document.body.classList.toggle('busy', on);
}

async function doCheck() {
  clearErrors();
  busy(true);
  try {
    const r = await api('POST', '/api/check', { plant: buildDesign().plant });
    resetResults();
    renderVerdict(r.all_hold, r.all_hold ? `All assumptions hold (n = ${r.dims.n}, m = ${r.dims.m}, p = ${r.dims.p}; ${r.case === 'matched' ? 'Case 1, matched' : 'Case 2, mismatched'})` : 'Some assumptions fail', []);
    renderAssumptions(r.assumptions);
  } catch (p) { showProblem(p); } finally { busy(false); }
}

async function doDesign() {
  clearErrors();
  busy(true);
  try {
    const req = buildDesign();
    // Every design made on the page is kept in the history (jobs always are).
    const report = await api('POST', '/api/design', { ...req, keep: true });
    resetResults();
    renderDesign(report, req.plant?.delay?.max);
    setDownloads(null, report);
  } catch (p) { showProblem(p); } finally { busy(false); }
}

// The design's LMIs as a script a reviewer re-runs (POST /api/export/cvxpy|yalmip): the
// response is the script itself, saved under the name the server gives.
async function doExport(format) {
  clearErrors();
  const info = $('#export-info');
  info.textContent = 'designing and writing the script…';
  const headers = { 'Content-Type': 'application/json' };
  const token = sessionToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  try {
    const res = await fetch(`/api/export/${format}`, { method: 'POST', headers, body: JSON.stringify(buildDesign()) });
    if (!res.ok) {
      const text = await res.text();
      let data = null;
      try { data = JSON.parse(text); } catch (_) { data = null; }
      if (res.status === 401) askForToken(data?.detail);
      throw (data && data.detail) ? data : { title: res.statusText, status: res.status, detail: text };
    }
    const blob = await res.blob();
    const m = /filename="([^"]+)"/.exec(res.headers.get('Content-Disposition') || '');
    const name = m ? m[1] : `design_lmis.${format === 'cvxpy' ? 'py' : 'm'}`;
    const a = document.createElement('a');
    a.href = URL.createObjectURL(blob);
    a.download = name;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    info.textContent = `saved ${name}; its last output line is JSON {criterion: {feasible, margin}}`;
  } catch (p) { info.textContent = ''; showProblem(p); }
}

// The Pareto set of output surfaces (POST /api/surfaces): a scatter of rate against ‖F‖.
async function doSurfaces() {
  clearErrors();
  busy(true);
  try {
    const set = await api('POST', '/api/surfaces', buildDesign());
    renderPareto(set);
  } catch (p) { showProblem(p); } finally { busy(false); }
}

const SVG = 'http://www.w3.org/2000/svg';
function svg(tag, attrs = {}, ...children) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}

function dampingColour(d) {
  const t = Math.max(0, Math.min(1, d));
  return `hsl(${Math.round(120 * t)}, 70%, 42%)`;
}

function renderPareto(set) {
  const box = $('#pareto');
  box.replaceChildren();
  const pts = set.candidates.map((c, i) => ({ c, i })).filter(p => p.c.observer_rate !== null && p.c.observer_rate !== undefined);
  const W = 560, H = 260, L = 62, R = 12, T = 12, B = 38;
  const xs = pts.map(p => p.c.f_norm);
  // The rate axis spans the valid designs when there are two or more (an invalid surface with
  // a positive rate would otherwise squash the front); points beyond it sit on the axis edge,
  // drawn dashed, with their value in the hover text.
  const valid = pts.filter(p => p.c.valid);
  const ys = (valid.length >= 2 ? valid : pts).map(p => p.c.observer_rate);
  const pad = (lo, hi) => (hi > lo ? [lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)] : [lo - 1, hi + 1]);
  const [x0, x1] = pad(Math.min(...xs), Math.max(...xs));
  const [y0, y1] = pad(Math.min(...ys), Math.max(...ys));
  const X = x => L + (x - x0) / (x1 - x0) * (W - L - R);
  const Y = y => H - B - (Math.max(y0, Math.min(y1, y)) - y0) / (y1 - y0) * (H - T - B);
  box.append(svg('rect', { x: L, y: T, width: W - L - R, height: H - T - B, fill: 'none', stroke: '#98a2b3' }));
  for (const k of [0, 0.5, 1]) {
    const xv = x0 + k * (x1 - x0), yv = y0 + k * (y1 - y0);
    box.append(svg('text', { x: X(xv), y: H - B + 14, 'text-anchor': 'middle', 'font-size': 11 }, fmt(xv, 3)));
    box.append(svg('text', { x: L - 6, y: Y(yv) + 4, 'text-anchor': 'end', 'font-size': 11 }, fmt(yv, 3)));
  }
  box.append(svg('text', { x: (L + W - R) / 2, y: H - 6, 'text-anchor': 'middle', 'font-size': 12 }, '‖F‖₂'));
  box.append(svg('text', { x: 14, y: (T + H - B) / 2, 'text-anchor': 'middle', 'font-size': 12, transform: `rotate(-90 14 ${(T + H - B) / 2})` }, 'observer rate λ (1/s)'));
  for (const { c, i } of pts) {
    const eig = c.eig_J.map(z => z.im === 0 ? fmt(z.re) : `${fmt(z.re)} ${z.im < 0 ? '−' : '+'} ${fmt(Math.abs(z.im))}i`).join(', ');
    const title = `F = ${matrixText(c.F)}\neig J = ${eig}\nλ = ${fmt(c.observer_rate)} 1/s, damping ${fmt(c.min_damping, 3)}, ‖F‖ = ${fmt(c.f_norm)}\ngains k1…k4 = ${(c.gains || []).map(g => fmt(g)).join(', ')} (max ${fmt(c.gain_max)}), certified delay ${c.certified_delay === null ? '—' : (c.certified_delay_at_cap ? '≥ ' : '') + fmt(c.certified_delay) + ' s'}\n${c.valid ? 'valid' : 'not valid: ' + c.reasons.join(', ')}${c.on_box ? '\non the search box' : ''}`;
    const colour = dampingColour(c.min_damping);
    const dot = svg('circle', {
      cx: X(c.f_norm), cy: Y(c.observer_rate), r: 6, class: 'pareto-point', 'data-index': i,
      fill: c.valid ? colour : 'white', stroke: colour, 'stroke-width': 2, style: 'cursor: pointer',
      ...(c.observer_rate > y1 || c.observer_rate < y0 ? { 'stroke-dasharray': '3 2', 'data-off-scale': 'true' } : {}),
    }, svg('title', {}, title + (c.observer_rate > y1 || c.observer_rate < y0 ? '\n(off the rate axis: drawn at its edge)' : '')));
    dot.addEventListener('click', () => designWithSurface(c));
    box.append(dot);
    if (i === set.chosen) box.append(svg('circle', { cx: X(c.f_norm), cy: Y(c.observer_rate), r: 10, fill: 'none', stroke: '#101828', 'stroke-width': 1.5, class: 'pareto-chosen', 'pointer-events': 'none' }));
  }
  const ch = set.chosen !== null && set.chosen !== undefined ? set.candidates[set.chosen] : null;
  $('#pareto-info').textContent = `${set.candidates.length} non-dominated surfaces from ${set.evaluations} evaluations (${fmt(set.search_ms, 3)} ms). Default choice: ${ch ? `F = ${matrixText(ch.F)}, λ = ${fmt(ch.observer_rate)}, damping ${fmt(ch.min_damping, 3)}` : 'none (no valid candidate)'} — ${set.rule}.${set.notes.length ? ' ' + set.notes.join(' ') : ''}`;
  $('#sec-pareto').hidden = false;
}

// Design (and, if asked, simulate) with a candidate's F as the given surface.
function designWithSurface(c) {
  setVal('surface.route', 'given');
  setVal('surface.F', JSON.stringify(c.F));
  syncVisibility();
  updatePreview();
  return $('#pareto-simulate').checked ? doSimulate() : doDesign();
}

function progress(fraction, text) {
  $('#progress-wrap').hidden = false;
  $('#progress-bar').style.width = `${Math.round(100 * Math.max(0, Math.min(1, fraction)))}%`;
  $('#progress-text').textContent = text;
}

// Submit the batch as a job, follow its server-sent events (falling back to polling), render.
async function doSimulate() {
  clearErrors();
  busy(true);
  try {
    const req = buildRequest();
    const created = await api('POST', '/api/jobs', req);
    progress(0, `job ${created.id.slice(0, 8)} queued (${created.total_runs} runs)`);
    let status = await followJob(created);
    // With a token, the status document (not the event stream) carries the fresh signed link
    // of the recording.
    if (sessionToken() && status.state === 'succeeded') status = await api('GET', created.status_url);
    if (status.state === 'failed') throw status.error || { title: 'Job failed', detail: 'the job failed' };
    resetResults();
    renderOutcome(status.result, req.plant?.delay?.max);
    progress(1, `done: ${status.total_runs} runs in ${fmt(status.elapsed_secs, 3)} s`);
    // The result's address: a refresh (or a shared link, with a token) reopens it.
    history.replaceState(history.state, '', `#/job/${created.id}`);
  } catch (p) {
    $('#progress-wrap').hidden = true;
    showProblem(p);
  } finally { busy(false); }
}

function followJob(created) {
  return new Promise((resolve, reject) => {
    let settled = false;
    const onProgress = (p) => progress(p.progress, `${p.state}: ${p.done_runs} / ${p.total_runs} runs`);
    const poll = async () => {
      while (!settled) {
        try {
          const s = await api('GET', created.status_url);
          onProgress(s);
          if (s.state === 'succeeded' || s.state === 'failed') { settled = true; resolve(s); return; }
        } catch (e) { settled = true; reject(e); return; }
        await new Promise(r => setTimeout(r, 400));
      }
    };
    if (!window.EventSource) { poll(); return; }
    const es = new EventSource(created.events_url);
    es.addEventListener('progress', ev => onProgress(JSON.parse(ev.data)));
    const finish = ev => { es.close(); if (!settled) { settled = true; resolve(JSON.parse(ev.data)); } };
    es.addEventListener('done', finish);
    es.addEventListener('failed', finish);
    es.onerror = () => { es.close(); if (!settled) poll(); };
  });
}

// ---------------------------------------------------------------------------------------
// Rendering

function resetResults() {
  $('#placeholder').hidden = true;
  for (const s of ['#sec-assumptions', '#sec-gains', '#sec-lmi', '#sec-delay', '#sec-surface', '#sec-plots', '#sec-metrics', '#sec-warnings', '#sec-compare']) $(s).hidden = true;
  $('#compare-bar').hidden = true;
  $('#verdict').replaceChildren();
  $('#downloads').hidden = true;
}

function renderVerdict(ok, text, reasons) {
  const box = el('div', { class: 'verdict ' + (ok ? 'ok' : 'bad') }, el('strong', {}, ok ? '✓ ' : '✗ '), text);
  if (reasons && reasons.length) {
    const ul = el('ul');
    for (const r of reasons) ul.append(el('li', {}, el('code', {}, r.id), r.undecided ? ' (undecided)' : '', ` ${r.detail}`, r.margin !== null && r.margin !== undefined ? ` (margin ${fmt(r.margin)})` : ''));
    box.append(ul);
  }
  $('#verdict').replaceChildren(box);
}

function renderAssumptions(list) {
  const tb = $('#assumptions-table tbody');
  tb.replaceChildren();
  for (const a of list || []) {
    tb.append(el('tr', { class: a.ok ? 'ok' : 'bad' },
      el('td', { class: 'mark' }, a.ok ? '✓' : '✗'), el('td', {}, el('code', {}, a.id)), el('td', { class: 'num' }, fmt(a.margin)), el('td', {}, a.detail)));
  }
  $('#sec-assumptions').hidden = false;
}

function renderGains(g) {
  const tb = $('#gains tbody');
  tb.replaceChildren();
  for (const k of ['k1', 'k2', 'k3', 'k4']) {
    tb.append(el('tr', {}, el('th', {}, k), el('td', { class: 'num gain-used' }, fmt(g[k], 5)), el('td', { class: 'num' }, fmt(g.bounds_derived?.[k], 5)),
      el('td', { class: 'num' }, fmt(g.bounds_paper?.[k], 5)), el('td', { class: 'num' }, fmt(g.difference?.[k], 4))));
  }
  $('#gains-notes').textContent = `rule: ${g.rule}, margin ${fmt(g.margin)}, km effective ${fmt(g.k_m_effective)}. ${(g.notes || []).join(' ')}`;
  $('#sec-gains').hidden = false;
}

function lmiRow(label, r, extra) {
  if (!r) return null;
  // feasible: true (certified), false (decided infeasible), null (undecided: stopped by a limit).
  const verdict = r.feasible === true ? 'feasible' : r.feasible === false ? 'infeasible' : `undecided (${r.status})`;
  const check = r.certificate_max_eig === null || r.certificate_max_eig === undefined
    ? (r.certificate_agrees ? 'n/a' : 'disagrees')
    : `${r.certificate_agrees ? 'agrees' : 'DISAGREES'}, λmax = ${fmt(r.certificate_max_eig)}`;
  return el('tr', { class: r.feasible === true ? 'ok' : r.feasible === false ? 'bad' : 'undecided', title: (r.notes || []).join('\n') },
    el('td', {}, label, extra ? el('span', { class: 'hint' }, ' ' + extra) : ''),
    el('td', {}, verdict), el('td', { class: 'num' }, fmt(r.margin)), el('td', {}, check),
    el('td', { class: 'num' }, `${fmt(r.solve_ms, 3)} ms`), el('td', {}, el('code', {}, r.status)));
}

function renderLmis(report) {
  const tb = $('#lmi-table tbody');
  tb.replaceChildren();
  const rows = [
    lmiRow('observer (17), corrected', report.observer?.lmi),
    lmiRow('sliding mode (37), corrected', report.sliding?.paper),
    lmiRow('sliding mode, delay-independent LK', report.sliding?.lk_delay_independent),
  ];
  const dd = report.sliding?.delay_dependent;
  if (dd) rows.push(lmiRow('sliding mode, delay-dependent', dd.result, `h* = ${fmt(dd.h_max)} s${dd.hit_cap ? ' (cap)' : ''}, ${dd.solves} solves`));
  for (const r of rows) if (r) tb.append(r);
  $('#sec-lmi').hidden = false;
}

function matrixBlock(name, m) {
  if (!m) return null;
  let text;
  if (Array.isArray(m) && m.length && Array.isArray(m[0])) {
    const cells = m.map(r => r.map(x => fmt(x, 4)));
    const w = Math.max(...cells.flat().map(s => s.length), 1);
    text = cells.map(r => r.map(s => s.padStart(w)).join('  ')).join('\n');
  } else if (Array.isArray(m)) {
    text = m.map(z => (typeof z === 'object' && z !== null ? `${fmt(z.re)}${z.im >= 0 ? '+' : '−'}${fmt(Math.abs(z.im))}i` : fmt(z))).join(', ');
  } else text = String(m);
  return el('div', { class: 'matrix' }, el('div', { class: 'mname' }, name), el('pre', {}, text || '(empty)'));
}

function renderSurface(report) {
  const s = report.surface || {};
  const box = $('#surface');
  box.replaceChildren();
  box.append(el('p', {}, `route ${s.route}; FC = S residual ${fmt(s.fc_residual)} (${s.realizable ? 'realizable' : 'NOT realizable'}); case ${report.case?.case}; observer rate λ = ${fmt(report.observer?.rate)}; k = ${fmt(report.observer?.k)}; reaching time ≤ ‖σ(0)‖ · ${fmt(report.reaching_time_bound?.secs_per_unit_sigma)} s`));
  for (const [name, m] of [['S', s.S], ['F', s.F], ['J', s.J], ['Jd', s.Jd], ['W', s.W], ['eig(J)', s.eig_J]]) {
    const b = matrixBlock(name, m);
    if (b) box.append(b);
  }
  $('#sec-surface').hidden = false;
}

// dBar: the d̄ of the request that produced the report (marked on its delay charts).
function renderDesign(report, dBar) {
  const name = report.name ? ': ' + report.name : '';
  const text = report.valid ? `Valid design${name}`
    : report.verdict === 'undecided' ? `Undecided${name} — these conditions could not be decided (a solve stopped by a limit):`
    : `Not valid${name} — every failed condition:`;
  renderVerdict(report.valid, text, report.reasons);
  renderAssumptions(report.assumptions);
  renderGains(report.gains);
  renderLmis(report);
  renderDelayCharts(report, dBar);
  renderSurface(report);
  renderWarnings(report.warnings);
  shownDesign = { report, label: designLabel(report) };
  $('#compare-bar').hidden = false;
  renderCompare();
}

// ---------------------------------------------------------------------------------------
// Two designs side by side: the pinned one (column A) and the one shown (column B).

function designLabel(report) {
  const s = report.surface || {};
  return `${report.name ? report.name + ', ' : ''}route ${s.route}, F = ${matrixText(s.F)}`;
}

function minDamping(eig) {
  return (eig || []).reduce((m, z) => { const r = Math.hypot(z.re, z.im); return Math.min(m, r > 0 ? -z.re / r : 0); }, 1);
}

const eigText = eig => (eig || []).map(z => (z.im === 0 ? fmt(z.re) : `${fmt(z.re)} ${z.im < 0 ? '−' : '+'} ${fmt(Math.abs(z.im))}i`)).join(', ');

// The largest delay each criterion of the sliding-motion chart certifies ("≥" at the cap).
function certifiedDelays(report) {
  const out = {};
  for (const c of report.sliding?.delay_chart?.certified || []) out[c.criterion] = c;
  return out;
}

// Rows of the comparison: [label, value getter, 'low' | 'high' | null (which is better), text].
function compareRows(a, b) {
  const gains = k => r => r.gains?.[k];
  const lmi = r => r?.feasible === true ? r.margin : null;
  const rows = [
    ['verdict', r => (r.valid ? 'valid' : r.verdict === 'undecided' ? 'undecided' : 'not valid'), null],
    ['F', r => matrixText(r.surface?.F), null],
    ['S', r => matrixText(r.surface?.S), null],
    ['eig J', r => eigText(r.surface?.eig_J), null],
    ['min damping of eig J', r => minDamping(r.surface?.eig_J), 'high'],
    ['observer rate λ (1/s)', r => r.observer?.rate, 'low'],
    ['transient constant k', r => r.observer?.k, 'low'],
    ['k1', gains('k1'), 'low'], ['k2', gains('k2'), 'low'], ['k3', gains('k3'), 'low'], ['k4', gains('k4'), 'low'],
    ['reaching time per unit ‖σ(0)‖ (s)', r => r.reaching_time_bound?.secs_per_unit_sigma, 'low'],
    ['margin, observer LMI (17)', r => lmi(r.observer?.lmi), 'high'],
    ['margin, sliding LMI (37)', r => lmi(r.sliding?.paper), 'high'],
    ['margin, delay-independent LK', r => lmi(r.sliding?.lk_delay_independent), 'high'],
  ];
  const names = new Set([...Object.keys(certifiedDelays(a)), ...Object.keys(certifiedDelays(b))]);
  for (const name of names) {
    rows.push([`certified delay, ${CRITERION_NAMES[name] || name} (s)`, r => certifiedDelays(r)[name]?.h_max, 'high',
      r => { const c = certifiedDelays(r)[name]; return c ? (c.hit_cap ? '≥ ' : '') + fmt(c.h_max) : '—'; }]);
  }
  return rows;
}

function renderCompare() {
  const on = pinnedDesign !== null && shownDesign !== null && pinnedDesign !== shownDesign;
  $('#btn-unpin').hidden = pinnedDesign === null;
  $('#pin-info').textContent = pinnedDesign ? `pinned: ${pinnedDesign.label}` : '';
  $('#sec-compare').hidden = !on;
  if (!on) return;
  const a = pinnedDesign.report, b = shownDesign.report;
  $('#compare-a').textContent = 'pinned: ' + pinnedDesign.label;
  $('#compare-b').textContent = 'shown: ' + shownDesign.label;
  const tb = $('#compare-table tbody');
  tb.replaceChildren();
  for (const [label, get, better, text] of compareRows(a, b)) {
    const va = get(a), vb = get(b);
    const show = (r, v) => (text ? text(r) : fmt(v));
    let mark = ['', ''];
    if (better && typeof va === 'number' && typeof vb === 'number' && va !== vb) {
      const aWins = better === 'low' ? va < vb : va > vb;
      mark = aWins ? [' ◀', ''] : ['', ' ▶'];
    }
    tb.append(el('tr', { 'data-row': label }, el('th', {}, label),
      el('td', { class: 'num compare-a' }, show(a, va) + mark[0]), el('td', { class: 'num compare-b' }, show(b, vb) + mark[1])));
  }
}

function pinDesign() {
  if (!shownDesign) return;
  pinnedDesign = shownDesign;
  renderCompare();
}

function unpinDesign() {
  pinnedDesign = null;
  renderCompare();
}

function renderWarnings(list) {
  const ul = $('#warnings');
  ul.replaceChildren();
  for (const w of list || []) ul.append(el('li', {}, w));
  $('#sec-warnings').hidden = !(list && list.length);
}

function scenarioLabel(run) {
  const sc = run.scenario?.scenario || run.scenario || {};
  const mc = run.scenario?.monte_carlo_index;
  return `${sc.name ? sc.name + ' ' : ''}Σ ${sc.uncertainty ?? '?'}, ζ ${sc.disturbance ?? '?'}, seed ${sc.seed ?? '?'}${mc !== null && mc !== undefined ? `, mc ${mc}` : ''}`;
}

function renderOutcome(result, dBar) {
  lastResult = result;
  if (result.design) renderDesign(result.design, dBar);
  else renderVerdict(false, 'No design (open loop)', []);
  // One sentence when any run is outside the theory, and why (the API's theory_note).
  if (result.theory_note) $('#verdict .verdict')?.append(el('p', { class: 'theory-note', id: 'theory-note' }, '⚠ Runs outside the theory: ' + result.theory_note));
  const runs = result.runs || result.batch?.runs || [];
  renderPlots(runs);
  renderMetrics(runs, result.summary || result.batch?.summary);
  renderWarnings([...(result.design?.warnings || []), ...(result.warnings || [])]);
  setDownloads(result.recording, result);
}

function setDownloads(recording, doc) {
  const rrd = $('#download-rrd');
  // A plain link cannot send the token: with one in force the result carries a signed link.
  if (recording && doc?.recording_signed_url) recording = doc.recording_signed_url;
  const viewer = $('#open-viewer');
  if (recording) {
    // The Rerun web viewer opens absolute URLs whose path ends in .rrd; with a token in force
    // both the recording and the viewer's page come as signed links.
    const rrdUrl = new URL(doc?.recording_signed_url || `${recording}.rrd`, window.location.origin).href;
    const page = doc?.viewer_signed_url || '/viewer/';
    viewer.href = `${page}${page.includes('?') ? '&' : '?'}url=${encodeURIComponent(rrdUrl)}`;
    viewer.hidden = false;
  } else viewer.hidden = true;
  if (recording) {
    rrd.href = recording;
    rrd.setAttribute('download', `ftsmc-${recording.split('?')[0].split('/').pop()}.rrd`);
    rrd.hidden = false;
  } else rrd.hidden = true;
  if (jsonUrl) URL.revokeObjectURL(jsonUrl);
  jsonUrl = URL.createObjectURL(new Blob([JSON.stringify(doc, null, 2)], { type: 'application/json' }));
  $('#download-json').href = jsonUrl;
  $('#downloads').hidden = false;
}

// Plot series [{t, y, color, dash, width}] on a canvas with axes, grid and tick labels.
function plot(canvas, series, opts = {}) {
  const dpr = window.devicePixelRatio || 1;
  const cssW = canvas.clientWidth || canvas.width;
  const cssH = canvas.clientHeight || canvas.height;
  canvas.width = Math.round(cssW * dpr);
  canvas.height = Math.round(cssH * dpr);
  const g = canvas.getContext('2d');
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.clearRect(0, 0, cssW, cssH);
  const L = 58, R = 10, T = 10, B = 28;
  const W = cssW - L - R, H = cssH - T - B;
  // The plot area (inside the axes) in canvas pixels, as drawn: the browser test checks the
  // drawn pixels against it.
  canvas.dataset.plotArea = [L, T, W, H].map(v => Math.round(v * dpr)).join(' ');
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity, points = 0;
  for (const s of series) {
    for (let i = 0; i < s.t.length; i++) {
      const x = s.t[i], y = s.y[i];
      if (!Number.isFinite(x) || !Number.isFinite(y)) continue;
      x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      points++;
    }
  }
  canvas.dataset.points = String(points);
  canvas.dataset.series = String(series.length);
  g.font = '11px system-ui, sans-serif';
  g.fillStyle = '#666';
  if (!points) { g.fillText('no data', L + 10, T + 20); return; }
  if (x1 === x0) x1 = x0 + 1;
  const flat = (a, b) => b - a <= 1e-9 * Math.max(Math.abs(a), Math.abs(b));
  if (flat(y0, y1)) { const c = (y0 + y1) / 2, h = Math.abs(c) > 0 ? 0.1 * Math.abs(c) : 1; y0 = c - h; y1 = c + h; }
  const pad = 0.05 * (y1 - y0); y0 -= pad; y1 += pad;
  const X = x => L + (x - x0) / (x1 - x0) * W;
  const Y = y => T + (1 - (y - y0) / (y1 - y0)) * H;
  const ticks = (a, b, n) => {
    const step0 = (b - a) / n, mag = Math.pow(10, Math.floor(Math.log10(step0)));
    const step = [1, 2, 5, 10].map(f => f * mag).find(s => s >= step0) || step0;
    const out = [];
    for (let k = Math.ceil(a / step); k * step <= b + 1e-9 * step && out.length < 50; k++) out.push(k * step);
    const big = Math.max(Math.abs(a), Math.abs(b));
    const decimals = Math.max(0, Math.ceil(-Math.log10(step) - 1e-9));
    const label = v => (decimals <= 6 && big < 1e6 ? v.toFixed(decimals) : v.toExponential(Math.min(6, Math.max(1, Math.ceil(Math.log10(big / step))))));
    return out.map(v => [v, label(v)]);
  };
  g.strokeStyle = '#e5e5e5'; g.lineWidth = 1;
  g.textAlign = 'right'; g.textBaseline = 'middle';
  for (const [v, text] of ticks(y0, y1, 5)) { g.beginPath(); g.moveTo(L, Y(v)); g.lineTo(L + W, Y(v)); g.stroke(); g.fillText(text, L - 4, Y(v)); }
  g.textAlign = 'center'; g.textBaseline = 'top';
  for (const [v, text] of ticks(x0, x1, 6)) { g.beginPath(); g.moveTo(X(v), T); g.lineTo(X(v), T + H); g.stroke(); g.fillText(text, X(v), T + H + 4); }
  g.fillText(opts.xlabel || 't (s)', L + W / 2, T + H + 15);
  if (y0 < 0 && y1 > 0) { g.strokeStyle = '#aaa'; g.beginPath(); g.moveTo(L, Y(0)); g.lineTo(L + W, Y(0)); g.stroke(); }
  g.strokeStyle = '#888'; g.strokeRect(L, T, W, H);
  g.save(); g.beginPath(); g.rect(L, T, W, H); g.clip();
  for (const s of series) {
    g.strokeStyle = s.color; g.lineWidth = s.width || 1.4; g.setLineDash(s.dash || []);
    g.beginPath();
    let pen = false;
    for (let i = 0; i < s.t.length; i++) {
      const x = s.t[i], y = s.y[i];
      if (!Number.isFinite(x) || !Number.isFinite(y)) { pen = false; continue; }
      if (pen) g.lineTo(X(x), Y(y)); else { g.moveTo(X(x), Y(y)); pen = true; }
    }
    g.stroke();
  }
  g.restore();
  g.setLineDash([]);
}

const column = (rows, j) => (rows || []).map(r => (Array.isArray(r) ? r[j] : r));

function renderPlots(runs) {
  const sig = [], xs = [], us = [], es = [];
  const shown = runs.slice(0, COLORS.length);
  shown.forEach((run, i) => {
    const tr = run.traces || {};
    const t = tr.t || [];
    const color = COLORS[i % COLORS.length];
    const comps = (rows, out) => {
      const width = rows && rows.length && Array.isArray(rows[0]) ? rows[0].length : 0;
      for (let j = 0; j < width; j++) out.push({ t, y: column(rows, j), color, dash: DASHES[j % DASHES.length] });
    };
    comps(tr.sigma, sig);
    comps(tr.x, xs);
    comps(tr.u, us);
    if (tr.e_norm && tr.e_norm.length) es.push({ t, y: tr.e_norm, color });
    if (tr.eta && tr.eta.length) es.push({ t, y: tr.eta, color, dash: [6, 3] });
  });
  plot($('#plot-sigma'), sig);
  plot($('#plot-x'), xs);
  plot($('#plot-u'), us);
  plot($('#plot-e'), es);
  plot($('#plot-transient'), transientSeries(shown));
  const legend = $('#plots-legend');
  legend.replaceChildren();
  shown.forEach((run, i) => legend.append(el('span', { class: 'swatch', style: `background:${COLORS[i % COLORS.length]}` }), ` run ${run.index ?? i}: ${scenarioLabel(run)}  `));
  if (runs.length > shown.length) legend.append(`(first ${shown.length} of ${runs.length} runs shown)`);
  $('#sec-plots').hidden = false;
}

// The transient metrics drawn: ‖x(t)‖/‖x(0)‖ per run, the 2 % band, each run's settling time
// (a dotted vertical line up to its peak ratio) and its peak ratio (a short dash at that height).
function transientSeries(runs) {
  const out = [];
  let tEnd = 0;
  runs.forEach((run, i) => {
    const tr = run.traces || {};
    const t = tr.t || [];
    const rows = tr.x || [];
    if (!t.length || !rows.length) return;
    const norm = r => Math.hypot(...(Array.isArray(r) ? r : [r]));
    const n0 = norm(rows[0]);
    if (!(n0 > 0)) return;
    const color = COLORS[i % COLORS.length];
    out.push({ t, y: rows.map(r => norm(r) / n0), color });
    tEnd = Math.max(tEnd, t[t.length - 1]);
    const m = run.metrics || {};
    const peak = m.peak_ratio;
    if (Number.isFinite(m.settling_time)) out.push({ t: [m.settling_time, m.settling_time], y: [0, Number.isFinite(peak) ? peak : 1], color, dash: [2, 3], width: 1 });
    if (Number.isFinite(peak)) out.push({ t: [0, 0.04 * t[t.length - 1]], y: [peak, peak], color, dash: [4, 2], width: 2 });
  });
  if (tEnd > 0) out.push({ t: [0, tEnd], y: [0.02, 0.02], color: '#98a2b3', dash: [6, 4], width: 1 });
  return out;
}

// The proofs' assumptions as the API names them (sim::metrics::Assumption).
const ASSUMPTION_SYMBOL = { e0: 'e0', beta: 'β', epsilon: 'ε', gamma: 'γ' };

function renderMetrics(runs, summary) {
  const cols = [
    ['run', r => r.index],
    ['scenario', r => scenarioLabel(r)],
    ['‖σ(0)‖', r => r.metrics?.sigma0_norm],
    ['reaching time', r => r.metrics?.reaching_time],
    ['bound ‖σ(0)‖/α', r => r.metrics?.reaching_time_bound],
    ['within bound', r => r.metrics?.reached_within_bound],
    ['max ‖e‖/η', r => r.metrics?.max_e_over_eta],
    ['max ‖z‖', r => r.metrics?.max_z_norm],
    ['‖x(T)‖', r => r.metrics?.final_x_norm],
    ['peak ‖x‖/‖x(0)‖', r => r.metrics?.peak_ratio],
    ['2 % settling', r => r.metrics?.settling_time],
    ['peak ‖u‖', r => r.metrics?.peak_u],
    ['∫‖u‖²', r => r.metrics?.control_energy],
    ['chattering', r => r.metrics?.chattering_index],
    ['diverged', r => (r.diverged ? `at ${fmt(r.diverged_at)} s` : false)],
    ['outside theory', r => r.outside_theory],
    ['assumptions broken', r => (r.assumption_violations || []).map(v => `${ASSUMPTION_SYMBOL[v.assumption] || v.assumption}: ${fmt(v.observed, 3)} > ${fmt(v.assumed, 3)} at t = ${fmt(v.first_t, 3)} s`).join('; ') || 'none'],
  ];
  const thead = $('#metrics-table thead');
  thead.replaceChildren(el('tr', {}, ...cols.map(([h]) => el('th', {}, h))));
  const tb = $('#metrics-table tbody');
  tb.replaceChildren();
  for (const r of runs) {
    const bad = r.diverged || r.metrics?.reached_within_bound === false;
    tb.append(el('tr', { class: bad ? 'bad' : '' }, ...cols.map(([, f]) => el('td', { class: 'num' }, fmt(f(r))))));
  }
  if (summary) {
    $('#summary').textContent = `${summary.runs} runs; reached the band: ${fmt(100 * summary.reached_fraction, 3)} %` +
      (summary.reached_within_bound_fraction !== null && summary.reached_within_bound_fraction !== undefined ? `; within ‖σ(0)‖/α: ${fmt(100 * summary.reached_within_bound_fraction, 3)} %` : '') +
      `; diverged: ${summary.diverged}; outside theory: ${summary.outside_theory}` +
      (summary.assumption_violations ? ' (' + Object.entries(summary.assumption_violations).filter(([, c]) => c > 0).map(([a, c]) => `${ASSUMPTION_SYMBOL[a] || a} broken in ${c}`).join(', ') + ')' : '').replace(' ()', '');
  }
  $('#sec-metrics').hidden = false;
}

// ---------------------------------------------------------------------------------------
// Delay charts: the exact stability map of x' = A x + Ad x(t − d) (top row) above the delays
// each LMI criterion certifies (one row each), on one axis of delays [0, d_cap] (inline SVG,
// one user unit = one CSS pixel). The same drawing serves the design report's
// sliding.delay_chart / observer.delay_chart and the stand-alone POST /api/delay form.

const SVGNS = 'http://www.w3.org/2000/svg';
let chartSeq = 0;

function svgEl(tag, attrs = {}, ...children) {
  const e = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null) continue;
    if (k === 'text') e.textContent = v;
    else e.setAttribute(k, String(v));
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return e;
}
const svgTitle = text => svgEl('title', { text });

const CRITERION_NAMES = {
  jensen_constant_delay: 'Jensen, constant d',
  wirtinger_constant_delay: 'Wirtinger, constant d',
  jensen_rcc_time_varying_delay: 'Jensen RCC, time-varying d',
  wirtinger_rcc_time_varying_delay: 'Wirtinger RCC, time-varying d',
  robust_jensen_rcc_time_varying_delay: 'robust Jensen RCC, time-varying d',
  robust_wirtinger_rcc_time_varying_delay: 'robust Wirtinger RCC, time-varying d',
};
const criterionName = id => CRITERION_NAMES[id] || String(id).replace(/_/g, ' ');

// Round tick values on [a, b] (about n of them), with labels of just enough decimals.
function niceTicks(a, b, n) {
  const step0 = (b - a) / Math.max(1, n), mag = Math.pow(10, Math.floor(Math.log10(step0)));
  const step = [1, 2, 5, 10].map(f => f * mag).find(st => st >= step0 * (1 - 1e-9)) || step0;
  const decimals = Math.max(0, Math.ceil(-Math.log10(step) - 1e-9));
  const out = [];
  for (let k = Math.ceil(a / step - 1e-9); k * step <= b + 1e-9 * step && out.length < 40; k++) {
    const v = k * step;
    out.push([v, decimals <= 6 ? v.toFixed(decimals) : v.toExponential(2)]);
  }
  return out;
}

const plural = (k, one, many = one + 's') => `${k} ${k === 1 ? one : many}`;
// Share of the exactly stable delays certified, rounded down to 0.1 % (never overstated).
const coverageText = f => `${(Math.floor(1000 * Math.max(0, f) + 1e-6) / 10).toFixed(1)} %`;

// The chart as an SVG element `width` CSS pixels wide. dBar (optional): the design's d̄.
function delayChartSvg(chart, width, dBar) {
  const id = ++chartSeq;
  const dCap = chart.d_cap;
  const exact = chart.exact || { applies: false, reason: 'no exact map in the document' };
  const cmp = new Map((chart.comparison || []).map(c => [c.criterion, c]));
  const showFraction = !!exact.applies && cmp.size > 0;
  const LBL = 282, RGT = showFraction ? 72 : 24, T = 26, B = 40;
  const W = Math.max(LBL + RGT + 200, Math.floor(width));
  const x0 = LBL, x1 = W - RGT, pw = x1 - x0;
  const X = d => x0 + Math.max(0, Math.min(1, d / dCap)) * pw;
  const TRACK = 16;

  // Rows: the exact map, then one per criterion (a third text line when a row has a warning).
  const rows = [{ kind: 'exact' }, ...(chart.certified || []).map(c => ({ kind: 'criterion', c, cmp: cmp.get(c.criterion) }))];
  for (const r of rows) {
    r.warn = r.kind === 'criterion' && (r.c.undecided_solves > 0 || r.cmp?.certifies_unstable);
    r.h = r.warn ? 46 : 36;
  }
  const bodyH = rows.reduce((a, r) => a + r.h, 0);
  const axisY = T + bodyH + 2;
  const H = axisY + B;

  const svg = svgEl('svg', { class: 'dc-chart', width: W, height: H, viewBox: `0 0 ${W} ${H}`, role: 'img',
    'aria-label': `delay chart on [0, ${fmt(dCap)}] s: exact stability map and ${rows.length - 1} criteria` });
  svg.dataset.plotArea = [x0, T, pw, bodyH].join(' ');
  const hatch = `dc-hatch-${id}`;
  svg.append(svgEl('defs', {},
    svgEl('pattern', { id: hatch, patternUnits: 'userSpaceOnUse', width: 5, height: 5, patternTransform: 'rotate(45)' },
      svgEl('rect', { width: 5, height: 5, fill: '#d1fadf' }),
      svgEl('line', { x1: 1, y1: 0, x2: 1, y2: 5, stroke: '#12b76a', 'stroke-width': 2 }))));

  // Grid lines at the ticks, behind everything.
  const ticks = niceTicks(0, dCap, Math.max(3, Math.min(10, Math.floor(pw / 70))));
  const grid = svgEl('g', { class: 'dc-grid' });
  for (const [v] of ticks) grid.append(svgEl('line', { x1: X(v), x2: X(v), y1: T, y2: axisY, stroke: '#eaecf0', 'stroke-width': 1 }));
  svg.append(grid);
  if (showFraction) svg.append(svgEl('text', { class: 'dc-colhead', x: W - 4, y: T - 8, 'text-anchor': 'end', text: 'certified / stable' }));

  const stable = (exact.applies ? exact.stable_intervals || [] : []).map(([lo, hi]) => [lo, hi === null || hi === undefined ? dCap : hi, hi === null || hi === undefined]);
  const bar = (cls, lo, hi, y, fill, title) => {
    const a = X(lo), b = X(hi);
    return svgEl('rect', { class: cls, x: a, y, width: Math.max(1, b - a), height: TRACK, fill }, title ? svgTitle(title) : null);
  };
  const capArrow = (y, color) => svgEl('path', { class: 'dc-cap', d: `M${x1 + 3},${y + 2} L${x1 + 11},${y + TRACK / 2} L${x1 + 3},${y + TRACK - 2} Z`, fill: color });

  let top = T;
  for (const r of rows) {
    const g = svgEl('g', { class: 'dc-row', 'data-row': r.kind });
    const ty = top + 10;          // the track's top
    const label = svgEl('g', { class: 'dc-label' });
    if (r.kind === 'exact') {
      label.append(svgEl('text', { class: 'dc-name', x: 6, y: top + 15, text: 'exact (stable)' }));
      const detail = exact.applies
        ? `${plural((exact.crossings || []).length, 'crossing')} · ${plural(exact.unstable_roots_at_zero ?? 0, 'unstable root')} at d = 0`
        : 'no exact reference';
      label.append(svgEl('text', { class: 'dc-detail', x: 6, y: top + 29, text: detail }));
      g.append(label);
      if (exact.applies) {
        g.append(svgEl('rect', { class: 'dc-track dc-unstable', x: x0, y: ty, width: pw, height: TRACK, fill: '#fee4e2', stroke: '#fecdca' },
          svgTitle('not asymptotically stable (constant delay)')));
        for (const [lo, hi, open] of stable) {
          g.append(bar('dc-iv dc-stable', lo, hi, ty, `url(#${hatch})`, `exactly stable for ${fmt(lo)} < d < ${open ? `${fmt(hi)} (d_cap) and beyond` : fmt(hi)} s`));
          if (open) g.append(capArrow(ty, '#12b76a'));
        }
        if (!stable.length) g.append(svgEl('text', { class: 'dc-na', x: x0 + 6, y: ty + 12, text: `not asymptotically stable for any constant delay in [0, ${fmt(dCap)}] s` }));
      } else {
        const why = exact.reason || (exact.notes || []).slice(-1)[0] || 'not decided';
        const text = `${exact.reason ? 'not applicable' : 'not decided'}: ${why}`;
        const room = Math.floor((pw - 12) / 5.6);
        g.append(svgEl('rect', { class: 'dc-track', x: x0, y: ty, width: pw, height: TRACK, fill: '#f9fafb', stroke: '#eaecf0' }),
          svgEl('text', { class: 'dc-na', x: x0 + 6, y: ty + 12, text: text.length > room ? text.slice(0, room - 1) + '…' : text }, svgTitle(text)));
      }
    } else {
      const c = r.c;
      g.dataset.criterion = c.criterion;
      label.append(svgEl('text', { class: 'dc-name', x: 6, y: top + 15, text: criterionName(c.criterion) }, svgTitle(c.criterion)));
      const claim = c.claim === 'exactly' ? `tested d, ≤ ${fmt(c.spacing_secs, 3)} s apart` : 'all d ≤ h';
      label.append(svgEl('text', { class: 'dc-detail', x: 6, y: top + 29 },
        svgEl('tspan', { class: 'dc-hmax', text: `h_max = ${fmt(c.h_max)} s${c.hit_cap ? ' (cap)' : ''}` }), ` · ${claim}`));
      if (r.warn) {
        const parts = [];
        if (c.undecided_solves > 0) parts.push(`⚠ ${plural(c.undecided_solves, 'undecided solve')} of ${c.solves} (not certified)`);
        if (r.cmp?.certifies_unstable) parts.push('⚠ certifies exactly unstable delays');
        label.append(svgEl('text', { class: 'dc-warn', x: 6, y: top + 42, text: parts.join(' · ') }, svgTitle((c.notes || []).join('\n'))));
      }
      g.append(label);
      const track = svgEl('rect', { class: 'dc-track' + (c.undecided_solves > 0 ? ' dc-undecided' : ''), x: x0, y: ty, width: pw, height: TRACK,
        fill: '#f2f4f7', stroke: c.undecided_solves > 0 ? '#f79009' : '#eaecf0', 'stroke-dasharray': c.undecided_solves > 0 ? '4 2' : null,
        'stroke-width': c.undecided_solves > 0 ? 1.5 : 1 },
      svgTitle(`${c.criterion}: ${c.solves} solves${c.reused ? ` (+ ${c.reused} delays certified by a neighbour's variables)` : ''}${c.undecided_solves ? `, ${c.undecided_solves} undecided` : ''}, ${fmt(c.search_ms, 3)} ms; grid ${c.grid}, spacing ${fmt(c.spacing_secs)} s`));
      g.append(track);
      // The exactly stable delays, faint: where no certified bar covers them, "stable but not certified".
      for (const [lo, hi] of stable) {
        const ghost = bar('dc-ghost', lo, hi, ty, `url(#${hatch})`, null);
        ghost.setAttribute('opacity', '0.45');
        g.append(ghost);
      }
      const color = r.cmp?.certifies_unstable ? '#d92d20' : '#175cd3';
      for (const [lo, hi] of c.intervals || []) {
        g.append(bar('dc-iv dc-cert', lo, Math.min(hi, dCap), ty, color,
          `${c.criterion}: certified ${c.claim === 'exactly' ? 'at each tested delay in' : 'for every delay in'} [${fmt(lo)}, ${fmt(hi)}] s`));
      }
      if (c.hit_cap) g.append(capArrow(ty, color));
      if (showFraction && r.cmp) {
        // Nothing exactly stable: no share to speak of.
        g.append(svgEl('text', { class: 'dc-frac', x: W - 4, y: ty + 12, 'text-anchor': 'end', text: r.cmp.stable_secs > 0 ? coverageText(r.cmp.fraction) : '—' },
          svgTitle(`${fmt(r.cmp.certified_secs)} s certified of ${fmt(r.cmp.stable_secs)} s exactly stable`)));
      }
    }
    svg.append(g);
    top += r.h;
  }

  // Axis and ticks.
  const axis = svgEl('g', { class: 'dc-axis' });
  axis.append(svgEl('line', { class: 'dc-axis-line', x1: x0, x2: x1, y1: axisY, y2: axisY, stroke: '#667085', 'stroke-width': 1 }));
  for (const [v, text] of ticks) {
    axis.append(svgEl('g', { class: 'dc-tick' },
      svgEl('line', { x1: X(v), x2: X(v), y1: axisY, y2: axisY + 4, stroke: '#667085' }),
      svgEl('text', { x: X(v), y: axisY + 16, 'text-anchor': 'middle', text })));
  }
  axis.append(svgEl('text', { x: x0 + pw / 2, y: axisY + 32, 'text-anchor': 'middle', text: `delay d (s), up to d_cap = ${fmt(dCap)} s` }));
  svg.append(axis);

  // d̄ of the design.
  if (typeof dBar === 'number' && Number.isFinite(dBar) && dBar >= 0) {
    const inside = dBar <= dCap;
    const x = X(dBar);
    const label = `d̄ = ${fmt(dBar)} s${inside ? '' : ' (beyond d_cap) ▸'}`;
    const anchor = !inside || x > x1 - 40 ? 'end' : x < x0 + 40 ? 'start' : 'middle';
    const g = svgEl('g', { class: 'dc-dbar-group' });
    if (inside) g.append(svgEl('line', { class: 'dc-dbar', x1: x, x2: x, y1: T - 6, y2: axisY, stroke: '#101828', 'stroke-width': 1.5, 'stroke-dasharray': '5 3' }, svgTitle(label)));
    g.append(svgEl('text', { class: 'dc-dbar-label', x: inside ? x : x1, y: T - 10, 'text-anchor': anchor, text: label }));
    svg.append(g);
  }
  return svg;
}

function delayLegend(chart, dBar) {
  const item = (cls, text) => el('span', {}, el('span', { class: 'sw ' + cls }), text);
  const box = el('div', { class: 'dc-legend' });
  if (chart.exact?.applies) box.append(item('sw-stable', 'exactly stable'), item('sw-unstable', 'not stable'), item('sw-ghost', 'stable, not certified'));
  box.append(item('sw-cert', 'certified'));
  if ((chart.certified || []).some(c => c.undecided_solves > 0)) box.append(item('sw-undecided', 'undecided solves in the scan'));
  box.append(el('span', {}, '▸ still stable / certified at d_cap'));
  if (typeof dBar === 'number' && Number.isFinite(dBar)) box.append(item('sw-dbar', 'd̄ of the design'));
  return box;
}

function crossingsBlock(exact) {
  const box = el('div', { class: 'dc-crossings-block' });
  if (!exact?.applies) return box;
  const list = exact.crossings || [];
  box.append(el('p', { class: 'dc-sub' }, list.length
    ? `Imaginary-axis crossings in [0, d_cap] (${plural(exact.unstable_roots_at_zero ?? 0, 'root')} in Re s > 0 at d = 0)`
    : `No imaginary-axis crossing in [0, d_cap] (${plural(exact.unstable_roots_at_zero ?? 0, 'root')} in Re s > 0 at d = 0)`));
  if (!list.length) return box;
  const tb = el('tbody');
  for (const c of list) {
    tb.append(el('tr', {}, el('td', { class: 'num' }, fmt(c.h)), el('td', { class: 'num' }, fmt(c.omega)),
      el('td', { class: c.direction }, c.direction), el('td', { class: 'num' }, fmt(c.d_re_dh))));
  }
  box.append(el('table', { class: 'data dc-crossings' },
    el('thead', {}, el('tr', {}, el('th', {}, 'h (s)'), el('th', {}, 'ω (rad/s)'), el('th', {}, 'direction'), el('th', {}, 'Re dλ/dh'))), tb));
  return box;
}

function notesBlock(chart) {
  const box = el('div', { class: 'dc-notes-block' });
  if ((chart.notes || []).length) {
    const ul = el('ul', { class: 'dc-notes' });
    for (const n of chart.notes) ul.append(el('li', {}, n));
    box.append(ul);
  }
  const more = [];
  for (const n of chart.exact?.notes || []) more.push(['exact', n]);
  if (chart.exact && chart.exact.reason) more.push(['exact', chart.exact.reason]);
  for (const c of chart.certified || []) for (const n of c.notes || []) more.push([c.criterion, n]);
  const details = el('details', {}, el('summary', {}, `Method and criterion details (${(chart.certified || []).length} criteria, ${more.length} notes)`));
  const tb = el('tbody');
  for (const c of chart.certified || []) {
    tb.append(el('tr', {}, el('td', {}, el('code', {}, c.criterion)), el('td', {}, c.claim),
      el('td', {}, (c.intervals || []).map(([lo, hi]) => `[${fmt(lo)}, ${fmt(hi)}]`).join(' ∪ ') || '∅'),
      el('td', { class: 'num' }, fmt(c.h_max)), el('td', { class: 'num' }, `${c.solves}${c.reused ? ` + ${c.reused} reused` : ''}${c.undecided_solves ? ` (${c.undecided_solves} undecided)` : ''}`),
      el('td', { class: 'num' }, `${fmt(c.search_ms, 3)} ms`)));
  }
  details.append(el('table', { class: 'data' },
    el('thead', {}, el('tr', {}, ...['criterion', 'claim', 'certified intervals (s)', 'h_max (s)', 'solves', 'search'].map(h => el('th', {}, h)))), tb));
  const ul = el('ul');
  for (const [who, n] of more) ul.append(el('li', {}, el('code', {}, who), ' ', n));
  details.append(ul);
  box.append(details);
  return box;
}

// Draw `chart` into `host` (visible, so that its width is known); opts.dBar marks d̄.
function renderDelayChart(host, chart, opts = {}) {
  host._delay = { chart, opts };
  const tau = chart.tau_d === 'unknown' ? 'unknown (any rate)' : fmt(chart.tau_d);
  host.replaceChildren(
    el('p', { class: 'dc-head hint' }, `delays 0 … ${fmt(chart.d_cap)} s · τD = ${tau} · interval ends to ${fmt(chart.tol_secs)} s · computed in ${fmt(chart.chart_ms, 3)} ms`),
    el('div', { class: 'dc-svg' }),
    delayLegend(chart, opts.dBar),
    crossingsBlock(chart.exact),
    notesBlock(chart));
  drawDelaySvg(host);
  host.dataset.state = 'done';
}

function drawDelaySvg(host) {
  const box = $('.dc-svg', host);
  if (!box || !host._delay) return;
  box.replaceChildren(delayChartSvg(host._delay.chart, box.clientWidth || 760, host._delay.opts.dBar));
}

function renderDelayCharts(report, dBar) {
  const sliding = report.sliding?.delay_chart, observer = report.observer?.delay_chart;
  const sec = $('#sec-delay');
  if (!sliding && !observer) { sec.hidden = true; return; }
  sec.hidden = false;
  const d = typeof dBar === 'number' ? dBar : undefined;
  for (const [host, chart] of [[$('#delay-sliding'), sliding], [$('#delay-observer'), observer]]) {
    if (chart) renderDelayChart(host, chart, { dBar: d });
    else { host._delay = null; host.replaceChildren(el('p', { class: 'hint' }, 'no chart in the report')); }
  }
  const robust = (sliding?.certified || []).some(c => c.criterion.startsWith('robust_'));
  const matched = sliding && report.sliding?.uncertainty_enters === false;
  $('#delay-sliding-note').textContent = robust ? '— the robust rows include the uncertainty (ΔJ, ΔJd)'
    : matched ? '— the uncertainty is matched and does not enter the sliding motion: these rows hold for the uncertain motion too' : '';
}

// The stand-alone form: POST /api/delay.
const DELAY_PRESETS = {
  classic: { A: '[-2 0; 0 -0.9]', Ad: '[-1 0; -1 -1]', tau_d: '0', d_cap: '10', tol_secs: '0.001', grid: '40' },
  gu: { A: '[0 1; -2 0.1]', Ad: '[0 0; 1 0]', tau_d: '0', d_cap: '3', tol_secs: '0.001', grid: '40' },
};

function buildDelayRequest() {
  const f = $('#delay-form').elements;
  const v = name => f.namedItem(name).value.trim();
  const req = {};
  setOrDelete(req, 'A', matrixValue(v('A')) ?? '');
  setOrDelete(req, 'Ad', matrixValue(v('Ad')) ?? '');
  const tau = v('tau_d');
  setOrDelete(req, 'tau_d', /^unknown$/i.test(tau) ? 'unknown' : numberValue(tau));
  for (const k of ['d_cap', 'tol_secs', 'grid']) setOrDelete(req, k, numberValue(v(k)));
  return req;
}

async function doDelay(ev) {
  if (ev) ev.preventDefault();
  const scope = $('#delay-form'), box = $('#delay-error'), out = $('#delay-output'), btn = $('#btn-delay');
  clearErrors(scope, box);
  btn.disabled = true;
  const t0 = performance.now();
  out._delay = null;
  out.dataset.state = 'running';
  out.replaceChildren(el('p', { class: 'dc-running' }, 'Analysing delays…'));
  $('#delay-status').textContent = '';
  try {
    const chart = await api('POST', '/api/delay', buildDelayRequest());
    renderDelayChart(out, chart);
    $('#delay-status').textContent = `answered in ${fmt((performance.now() - t0) / 1000, 3)} s`;
  } catch (p) {
    out.replaceChildren();
    out.dataset.state = 'error';
    showProblem(p, scope, box);
  } finally { btn.disabled = false; }
}

let resizeTimer = null;
window.addEventListener('resize', () => {
  clearTimeout(resizeTimer);
  resizeTimer = setTimeout(() => { for (const h of $$('.dc-host')) if (h._delay && h.offsetParent) drawDelaySvg(h); }, 150);
});

// ---------------------------------------------------------------------------------------
// Start-up

async function loadHealth() {
  const h = $('#health');
  try {
    const r = await api('GET', '/api/health');
    h.textContent = `server ${r.version} · ${r.cpu_in_use}/${r.cpu_slots} CPU slots busy · ${r.jobs.running} jobs running` +
      (r.warnings && r.warnings.length ? ` · ⚠ ${r.warnings.join(' ')}` : '');
    h.className = r.warnings && r.warnings.length ? 'health bad' : 'health ok';
  } catch (_) {
    h.textContent = 'server unreachable';
    h.className = 'health bad';
  }
}

// ---------------------------------------------------------------------------------------
// History (GET /api/history): reopen a design or a job, pin a design, delete.

let historyBefore = null;

async function loadHistory(more = false) {
  try {
    const q = new URLSearchParams({ limit: '20' });
    if (more && historyBefore !== null) q.set('before', String(historyBefore));
    const page = await api('GET', `/api/history?${q}`);
    const tb = $('#history-table tbody');
    if (!more) tb.replaceChildren();
    for (const it of page.items) {
      const s = it.summary || {};
      const what = it.kind === 'job'
        ? (s.runs !== undefined ? `${s.runs} runs, ${s.outside_theory} outside theory, ${s.diverged} diverged` : '')
        : (s.gains ? `k = ${s.gains.map(g => fmt(g, 3)).join(', ')}; λ = ${fmt(s.observer_rate)}` : '');
      const open = el('button', { type: 'button', class: 'small history-open' }, 'Open');
      open.addEventListener('click', () => openHistory(it));
      const cells = [open];
      if (it.kind === 'design') {
        const pin = el('button', { type: 'button', class: 'small history-pin' }, 'Pin');
        pin.addEventListener('click', () => pinFromHistory(it.id));
        cells.push(pin);
      }
      const del = el('button', { type: 'button', class: 'small history-delete' }, 'Delete');
      del.addEventListener('click', async () => { try { await api('DELETE', `/api/history/${it.id}`); loadHistory(); } catch (p) { showProblem(p); } });
      cells.push(del);
      tb.append(el('tr', { 'data-id': it.id, 'data-kind': it.kind },
        el('td', {}, new Date(it.created_at * 1000).toLocaleString()), el('td', {}, it.kind), el('td', {}, it.name || ''),
        el('td', {}, it.state), el('td', {}, fmt(it.valid)), el('td', {}, what), el('td', {}, ...cells)));
    }
    historyBefore = page.next_before;
    $('#history-more').hidden = page.next_before === null;
    $('#sec-history').hidden = false;
  } catch (p) { showProblem(p); }
}

async function openHistory(it) {
  try {
    const item = await api('GET', `/api/history/${it.id}`);
    // With a token, the item's signed links come at its top level: give them to its result.
    if (item.result && item.recording_signed_url) Object.assign(item.result, { recording_signed_url: item.recording_signed_url, viewer_signed_url: item.viewer_signed_url });
    fillForm(item.request);
    resetResults();
    if (item.kind === 'design') {
      renderDesign(item.result, item.request.plant?.delay?.max);
      setDownloads(null, item.result);
      history.replaceState(history.state, '', `#/design/${it.id}`);
    } else if (item.result) {
      renderOutcome(item.result, item.request.plant?.delay?.max);
      history.replaceState(history.state, '', `#/job/${it.id}`);
    } else {
      renderVerdict(false, `Job ${it.id.slice(0, 8)} ${item.state}${item.error ? ': ' + item.error.detail : ''}`, []);
    }
  } catch (p) { showProblem(p); }
}

async function pinFromHistory(id) {
  try {
    const item = await api('GET', `/api/history/${id}`);
    pinnedDesign = { report: item.result, label: designLabel(item.result) };
    renderCompare();
  } catch (p) { showProblem(p); }
}

// `#/job/{id}` or `#/design/{id}` in the address: reopen that result (after a refresh).
async function openFromAddress() {
  const m = /^#\/(job|design)\/([0-9a-f]{32})$/.exec(window.location.hash);
  if (!m) return;
  await openHistory({ id: m[2], kind: m[1] });
}

async function init() {
  takeTokenFromAddress();
  $('#btn-history').addEventListener('click', () => loadHistory());
  $('#history-more').addEventListener('click', () => loadHistory(true));
  $('#token-form').addEventListener('submit', ev => {
    ev.preventDefault();
    const t = $('#token-input').value.trim();
    if (t) { sessionStorage.setItem(TOKEN_KEY, t); window.location.reload(); }
  });
  form.addEventListener('input', () => { updatePreview(); });
  form.addEventListener('change', () => { syncVisibility(); updatePreview(); });
  $('#add-scenario').addEventListener('click', () => { $('#scenarios').append(scenarioRow({ uncertainty: 'adversarial', disturbance: 'adversarial', seed: $$('#scenarios tr').length + 1 })); updatePreview(); });
  $('#btn-check').addEventListener('click', doCheck);
  $('#btn-design').addEventListener('click', doDesign);
  $('#btn-surfaces').addEventListener('click', doSurfaces);
  $('#btn-simulate').addEventListener('click', doSimulate);
  $('#btn-pin').addEventListener('click', pinDesign);
  $('#btn-export-cvxpy').addEventListener('click', () => doExport('cvxpy'));
  $('#btn-export-yalmip').addEventListener('click', () => doExport('yalmip'));
  $('#btn-unpin').addEventListener('click', unpinDesign);
  $('#delay-form').addEventListener('submit', doDelay);
  $('#delay-preset').addEventListener('change', () => {
    const p = DELAY_PRESETS[$('#delay-preset').value];
    if (!p) return;
    const f = $('#delay-form').elements;
    for (const [k, v] of Object.entries(p)) f.namedItem(k).value = v;
    clearErrors($('#delay-form'), $('#delay-error'));
  });
  $('#delay-form').addEventListener('input', ev => {
    if (ev.target.id === 'delay-preset') return;
    const p = DELAY_PRESETS[$('#delay-preset').value];
    const f = $('#delay-form').elements;
    if (p && Object.entries(p).some(([k, v]) => f.namedItem(k).value.trim() !== v)) $('#delay-preset').value = 'custom';
  });
  $('#preset').addEventListener('change', () => {
    const ex = examples.find(e => e.id === $('#preset').value);
    $('#preset-title').textContent = ex ? ex.title : '';
    if (ex) fillForm(ex.request);
  });
  loadHealth();
  setInterval(loadHealth, 10000);
  try {
    examples = await api('GET', '/api/examples');
    for (const ex of examples) $('#preset').append(el('option', { value: ex.id, text: `${ex.id} — ${ex.title}` }));
    if (examples.length) {
      $('#preset').value = examples[0].id;
      $('#preset-title').textContent = examples[0].title;
      fillForm(examples[0].request);
    } else fillForm({});
  } catch (p) { fillForm({}); showProblem(p); }
  await openFromAddress();
  document.body.dataset.ready = 'true';
}

init();
