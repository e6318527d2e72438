// End-to-end test of the studio page in headless Chromium (Debian's /usr/bin/chromium).
//
//   node tests/browser/e2e.mjs http://127.0.0.1:PORT/ [screenshot.png]
//
// Checks what the user sees, against what the API says:
//   - a bad matrix shows its error next to its field;
//   - "Design & simulate" on the matched preset (made longer and more varied through the
//     form: second scenario random, 2 Monte Carlo runs per scenario, 4 s at a 5 µs step)
//     moves the progress bar through at least two intermediate states before "done";
//   - the verdict, assumptions, gains, LMI table, batch metrics and summary shown on the page
//     equal the job's JSON (`GET /api/jobs/{id}`, fetched here, not by the page) to the digits
//     displayed;
//   - each plot (σ, x, u, ‖e‖/η) has its series drawn inside its axes, across the whole time
//     axis, scaled to fill the plot area, with one distinct colour per run;
//   - the transient plot draws ‖x‖/‖x(0)‖ per run with its settling and peak marks and the 2 % band;
//   - each run's "assumptions broken" cell and the summary's per-assumption counts match the API;
//   - the recording link downloads a .rrd that starts like a Rerun file, and "Open in viewer"
//     opens the studio's own Rerun web viewer (software WebGL) on it: the viewer reports that
//     recording open with the job's time range (screenshot artifacts/browser-viewer.png);
//   - the stand-alone delay analysis (classic plant, then Gu's plant) draws what
//     `POST /api/delay` (fetched here with the same body) says: one row for the exact map and
//     one per criterion, every interval where its ends lie on the axis read off the tick
//     labels (±2 px), h_max, cap and undecided marks, crossings and notes; its errors land
//     next to their fields; the design's delay charts (sliding motion, observer error) appear
//     after "Design & simulate", checked the same way against the job's JSON, with d̄ marked;
//   - the form column, the plots section and the classic delay chart look like the stored references
//     (tests/browser/reference/*.png, grayscale thumbnails of 4 px cells) at a coarse
//     tolerance; FTSMC_UPDATE_BROWSER_REFERENCE=1 rewrites them.
//   - on the trade-off preset: the default design pinned; the Pareto scatter draws the set,
//     rings the default, and clicking a point designs with exactly its F; the side-by-side
//     table then shows both designs' gains, observer rates and spectra as the two responses
//     say (the scatter's screenshot is docs/pareto.png when references are rewritten).
// Saves a screenshot. Exit code 0 on success; every failure prints the reason.
import { chromium } from 'playwright-core';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const url = process.argv[2];
const shot = process.argv[3] || 'artifacts/browser.png';
if (!url) {
  console.error('usage: node e2e.mjs URL [screenshot.png]');
  process.exit(2);
}
// A token-protected studio is given as URL?token=…: the page takes it from the address; the
// test's own API calls send it as a Bearer header.
const token = new URL(url).searchParams.get('token');
const auth = token ? { Authorization: `Bearer ${token}` } : {};
const here = path.dirname(fileURLToPath(import.meta.url));
const referenceDir = path.join(here, 'reference');
const updateReference = process.env.FTSMC_UPDATE_BROWSER_REFERENCE === '1';
const executablePath = process.env.CHROMIUM || '/usr/bin/chromium';
const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'ftsmc-chromium-'));
const downloadsDir = fs.mkdtempSync(path.join(os.tmpdir(), 'ftsmc-downloads-'));

function check(cond, message) {
  if (!cond) throw new Error(`check failed: ${message}`);
  console.log(`ok - ${message}`);
}

// ---------------------------------------------------------------------------------------
// Numbers as displayed

// A displayed number ("6.3283", "-0.5", "1.234e-4", "50120", "0") → its value and half a unit
// of its last significant digit (an integer's trailing zeros may be rounding: "50120" is
// 5.012e4); null if the text is not a plain number.
function parseShown(text) {
  const t = text.trim().replace(/\u2212/g, '-');
  const m = /^-?(\d+)(?:\.(\d+))?(?:e([+-]?\d+))?$/.exec(t);
  if (!m) return null;
  const decimals = m[2] ? m[2].length : -(/0*$/.exec(m[1].replace(/^0+(?=\d)/, ''))[0].length);
  const exp = m[3] ? Number(m[3]) : 0;
  return { value: Number(t), halfUlp: 0.5 * 10 ** (exp - decimals) };
}

// Does the text show x to its displayed precision, with at least `digits` significant digits
// right? (Trailing zeros may be dropped: "0.72" shows 0.72 at any precision.) null → "—",
// booleans → yes/no.
function shows(text, x, digits) {
  const t = (text ?? '').trim();
  if (x === null || x === undefined) return t === '—';
  if (typeof x === 'boolean') return t === (x ? 'yes' : 'no');
  if (typeof x !== 'number') return t === String(x);
  const p = parseShown(t);
  if (!p) return false;
  if (x === 0) return p.value === 0;
  const sig = 0.5 * 10 ** (Math.floor(Math.log10(Math.abs(x))) - digits + 1);
  return Math.abs(p.value - x) <= Math.min(p.halfUlp, sig) * (1 + 1e-9);
}

function checkShown(text, x, digits, what) {
  check(shows(text, x, digits), `${what}: the page shows "${(text ?? '').trim()}", the API says ${x}`);
}

// ---------------------------------------------------------------------------------------
// In the page: the pixels of one plot canvas

// Series pixels are the chromatic ones (the axes, grid, zero line and labels are grey; the
// canvas background is transparent). Returns where they are relative to the plot area the
// drawing code reports (data-plot-area, canvas pixels) and, for each colour of `palette` (the
// legend's swatches), how many series pixels have exactly that colour (±6 per channel;
// getImageData un-premultiplies, so an antialiased edge keeps its line's colour, while
// overlaps of two lines blend into neither).
function analysePlot([id, palette]) {
  const c = document.getElementById(id);
  const area = (c.dataset.plotArea || '').split(' ').map(Number);
  if (area.length !== 4 || area.some(v => !Number.isFinite(v))) return { id, error: `no data-plot-area on #${id}` };
  const [ax, ay, aw, ah] = area;
  const { width, height } = c;
  const d = c.getContext('2d').getImageData(0, 0, width, height).data;
  let series = 0, outside = 0, minY = Infinity, maxY = -Infinity, matched = 0;
  const columns = new Uint8Array(width);
  const perColour = palette.map(() => 0);
  for (let y = 0; y < height; y++) {
    for (let x = 0; x < width; x++) {
      const i = 4 * (y * width + x);
      const r = d[i], g = d[i + 1], b = d[i + 2], a = d[i + 3];
      if (a < 64 || Math.max(r, g, b) - Math.min(r, g, b) < 40) continue;
      series++;
      if (x < ax - 1 || x > ax + aw || y < ay - 1 || y > ay + ah) { outside++; continue; }
      minY = Math.min(minY, y); maxY = Math.max(maxY, y);
      if (x >= ax && x < ax + aw) columns[x] = 1;
      if (a < 96) continue;
      const k = palette.findIndex(p => Math.abs(p[0] - r) <= 6 && Math.abs(p[1] - g) <= 6 && Math.abs(p[2] - b) <= 6);
      if (k >= 0) { perColour[k]++; matched++; }
    }
  }
  let covered = 0;
  for (let x = Math.max(0, ax); x < Math.min(width, ax + aw); x++) covered += columns[x];
  return { id, area, series, outside, covered, minY, maxY, perColour, matched };
}

// ---------------------------------------------------------------------------------------
// In the page: what one delay chart (inline SVG in `sel`) draws, in CSS pixels

function readDelayChart(sel) {
  const host = document.querySelector(sel);
  const svg = host && host.querySelector('svg.dc-chart');
  if (!svg) return { error: `no delay chart is drawn in ${sel}` };
  const xs = e => { const b = e.getBoundingClientRect(); return { left: b.left, right: b.right, mid: (b.left + b.right) / 2 }; };
  // The visible text of an element (not its <title> tooltip).
  const visible = e => Array.from(e.childNodes).filter(n => n.nodeName !== 'title').map(n => n.textContent).join('');
  const text = (root, q) => { const e = root.querySelector(q); return e ? visible(e) : null; };
  const axis = svg.querySelector('.dc-axis-line');
  const dbar = svg.querySelector('.dc-dbar');
  return {
    visible: host.offsetParent !== null,
    axis: axis ? xs(axis) : null,
    ticks: Array.from(svg.querySelectorAll('.dc-tick'), t => ({ text: text(t, 'text'), x: xs(t.querySelector('line')).mid })),
    rows: Array.from(svg.querySelectorAll('.dc-row'), r => ({
      kind: r.dataset.row,
      criterion: r.dataset.criterion ?? null,
      name: text(r, '.dc-name') ?? '',
      detail: text(r, '.dc-detail') ?? '',
      warn: text(r, '.dc-warn') ?? '',
      na: text(r, '.dc-na'),
      undecidedTrack: !!r.querySelector('.dc-track.dc-undecided'),
      cap: !!r.querySelector('.dc-cap'),
      fraction: text(r, '.dc-frac'),
      intervals: Array.from(r.querySelectorAll('.dc-iv'), xs),
    })),
    dbar: dbar ? { x: xs(dbar).mid, label: text(svg, '.dc-dbar-label') } : null,
    crossings: Array.from(host.querySelectorAll('table.dc-crossings tbody tr'), tr => Array.from(tr.cells, c => c.textContent)),
    notes: Array.from(host.querySelectorAll('ul.dc-notes li'), li => li.textContent),
  };
}

// A criterion's displayed name must say what its id says (Jensen/Wirtinger, RCC, robust,
// constant or time-varying delay).
function nameFits(name, id) {
  const n = name.toLowerCase();
  return [['jensen', 'jensen'], ['wirtinger', 'wirtinger'], ['rcc', 'rcc'], ['robust', 'robust'], ['constant', 'constant'], ['time_varying', 'time-varying']]
    .every(([inId, inName]) => id.includes(inId) === n.includes(inName));
}

// The chart `shown` (readDelayChart) against the DelayChart document `chart`; dBar: the d̄
// that must be marked. Returns the axis scale (delay → px).
function checkDelayChart(name, shown, chart, dBar) {
  check(!shown.error, shown.error || `${name}: a delay chart is drawn`);
  check(shown.visible, `${name}: the chart is visible`);
  // The scale, read off the tick marks and their labels as an engineer reads it.
  const ticks = shown.ticks.map(t => ({ v: parseShown(t.text ?? '')?.value, x: t.x }));
  check(ticks.length >= 3 && ticks.every(t => Number.isFinite(t.v)), `${name}: ${ticks.length} numbered ticks (${shown.ticks.map(t => t.text).join(' ')})`);
  const first = ticks[0], last = ticks[ticks.length - 1];
  const px = v => first.x + (v - first.v) * (last.x - first.x) / (last.v - first.v);
  const worst = Math.max(...ticks.map(t => Math.abs(px(t.v) - t.x)));
  check(first.v === 0 && last.v <= chart.d_cap * (1 + 1e-9) && last.v >= 0.5 * chart.d_cap && worst < 0.5,
    `${name}: the ticks run from 0 to ${last.v} ≤ d_cap = ${chart.d_cap} on a linear axis (worst tick ${worst.toFixed(2)} px off)`);
  check(shown.axis && Math.abs(shown.axis.left - px(0)) <= 2 && Math.abs(shown.axis.right - px(chart.d_cap)) <= 2,
    `${name}: the axis line spans [0, d_cap] (${shown.axis?.left.toFixed(1)}–${shown.axis?.right.toFixed(1)} px; the ticks put them at ${px(0).toFixed(1)}–${px(chart.d_cap).toFixed(1)})`);
  const extents = (what, drawn, intervals) => {
    check(drawn.length === intervals.length, `${name}: ${what} draws ${drawn.length} intervals; the API has ${intervals.length}`);
    intervals.forEach(([lo, hi], i) => {
      const end = Math.min(hi ?? chart.d_cap, chart.d_cap);
      const d = drawn[i];
      check(Math.abs(d.left - px(lo)) <= 2 && Math.abs(d.right - px(end)) <= 2,
        `${name}: ${what} [${lo}, ${hi}] is drawn at ${d.left.toFixed(1)}–${d.right.toFixed(1)} px; the axis puts it at ${px(lo).toFixed(1)}–${px(end).toFixed(1)} (±2)`);
    });
  };

  check(shown.rows.length === 1 + chart.certified.length, `${name}: ${shown.rows.length} rows drawn = 1 exact + ${chart.certified.length} criteria`);
  const [exact, ...rows] = shown.rows;
  check(exact.kind === 'exact' && exact.name === 'exact (stable)', `${name}: the top row is "${exact.name}"`);
  if (chart.exact.applies) extents('the exact stable set', exact.intervals, chart.exact.stable_intervals);
  else {
    const reason = chart.exact.reason ?? '';
    const m = /^not applicable: (.*?)…?$/.exec(exact.na ?? '');
    check(exact.intervals.length === 0 && m && reason.startsWith(m[1]), `${name}: the exact row reads "${exact.na}" (the API: not applicable, ${reason})`);
  }
  chart.certified.forEach((c, i) => {
    const r = rows[i];
    check(r.criterion === c.criterion && nameFits(r.name, c.criterion), `${name}: row ${i + 2} is ${c.criterion} ("${r.name}")`);
    const hm = /^h_max = (\S+) s( \(cap\))?/.exec(r.detail);
    checkShown(hm?.[1], c.h_max, 4, `${name}: ${c.criterion} h_max`);
    check(!!hm?.[2] === c.hit_cap && r.cap === c.hit_cap, `${name}: ${c.criterion} is ${c.hit_cap ? '' : 'not '}marked as certified at d_cap (hit_cap = ${c.hit_cap})`);
    const undecided = c.undecided_solves > 0;
    check(r.undecidedTrack === undecided && r.warn.includes(`${c.undecided_solves} undecided`) === undecided,
      `${name}: ${c.criterion}: ${c.undecided_solves} undecided solves; marked ${r.undecidedTrack ? 'yes' : 'no'}${r.warn ? ` ("${r.warn}")` : ''}`);
    extents(`${c.criterion}`, r.intervals, c.intervals);
    const cov = (chart.comparison || []).find(x => x.criterion === c.criterion);
    if (chart.exact.applies && cov && cov.stable_secs === 0) check(r.fraction === '—', `${name}: ${c.criterion}: no exactly stable delay, no share shown ("${r.fraction}")`);
    else if (chart.exact.applies && cov) {
      const f = /^(\S+) %$/.exec(r.fraction ?? '');
      const v = f ? Number(f[1]) : NaN;
      check(v <= 100 * cov.fraction + 1e-9 && v > 100 * cov.fraction - 0.1 - 1e-9, `${name}: ${c.criterion} certifies "${r.fraction}" of the stable delays (the API: ${cov.fraction}, rounded down)`);
    }
  });
  const crossings = chart.exact.applies ? chart.exact.crossings : [];
  check(shown.crossings.length === crossings.length, `${name}: the crossings table has ${shown.crossings.length} rows; the API has ${crossings.length} crossings`);
  crossings.forEach((c, i) => {
    const [h, omega, direction] = shown.crossings[i];
    checkShown(h, c.h, 4, `${name}: crossing ${i + 1} h`);
    checkShown(omega, c.omega, 4, `${name}: crossing ${i + 1} ω`);
    check(direction === c.direction, `${name}: crossing ${i + 1} is ${direction}`);
  });
  check(JSON.stringify(shown.notes) === JSON.stringify(chart.notes || []), `${name}: the chart notes are shown (${shown.notes.length})`);
  if (dBar !== undefined) {
    check(shown.dbar && Math.abs(shown.dbar.x - px(dBar)) <= 2, `${name}: d̄ = ${dBar} s is marked at ${shown.dbar?.x.toFixed(1)} px (the axis: ${px(dBar).toFixed(1)})`);
    checkShown(/^d̄ = (\S+) s/.exec(shown.dbar.label ?? '')?.[1], dBar, 4, `${name}: the d̄ label "${shown.dbar.label}"`);
  } else check(!shown.dbar, `${name}: no d̄ is marked (none given)`);
  return px;
}

const sortedJson = v => JSON.stringify(v, (k, x) => (x && typeof x === 'object' && !Array.isArray(x) ? Object.fromEntries(Object.entries(x).sort()) : x));

// ---------------------------------------------------------------------------------------
// In a blank page: a PNG (base64) → a grayscale thumbnail of cols × rows cell means (or of
// cells of `cell` px; neither: the image's own gray values, for a stored thumbnail)

async function thumbnail({ b64, cols, rows, cell }) {
  const img = new Image();
  img.src = 'data:image/png;base64,' + b64;
  await img.decode();
  const W = img.naturalWidth, H = img.naturalHeight;
  const c = document.createElement('canvas');
  c.width = W; c.height = H;
  const g = c.getContext('2d');
  g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, W, H).data;
  if (cell) { cols = Math.max(1, Math.round(W / cell)); rows = Math.max(1, Math.round(H / cell)); }
  if (!cols) return { W, H, gray: Array.from({ length: W * H }, (_, i) => d[4 * i]) };
  const sum = new Float64Array(cols * rows), n = new Float64Array(cols * rows);
  for (let y = 0; y < H; y++) {
    const row = Math.min(rows - 1, Math.floor(y * rows / H)) * cols;
    for (let x = 0; x < W; x++) {
      const i = 4 * (y * W + x);
      const cell = row + Math.min(cols - 1, Math.floor(x * cols / W));
      sum[cell] += 0.299 * d[i] + 0.587 * d[i + 1] + 0.114 * d[i + 2];
      n[cell]++;
    }
  }
  const gray = Array.from(sum, (s, i) => Math.round(s / n[i]));
  const t = document.createElement('canvas');
  t.width = cols; t.height = rows;
  const tg = t.getContext('2d');
  const out = tg.createImageData(cols, rows);
  gray.forEach((v, i) => { out.data.set([v, v, v, 255], 4 * i); });
  tg.putImageData(out, 0, 0);
  return { W, H, cols, rows, gray, png: t.toDataURL('image/png').split(',')[1] };
}

// ---------------------------------------------------------------------------------------

const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath,
  headless: true,
  acceptDownloads: true,
  downloadsPath: downloadsDir,
  viewport: { width: 1440, height: 1000 },
  args: [
    '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync',
    '--font-render-hinting=none', '--disable-lcd-text', '--force-color-profile=srgb',
  ],
});
let failed = false;
const page = context.pages()[0] || await context.newPage();
const consoleErrors = [];
// The deliberate 422 below is logged by Chromium as a failed resource load; that is expected.
page.on('console', m => { if (m.type() === 'error' && !m.text().includes('status of 422')) consoleErrors.push(m.text()); });
page.on('pageerror', e => consoleErrors.push(String(e)));
try {
  await page.goto(url, { waitUntil: 'load' });
  await page.waitForSelector('body[data-ready="true"]', { timeout: 30_000 });
  if (token) {
    check(!page.url().includes('token='), `the page removed the token from the address bar (${page.url()})`);
    const bare = await page.request.get(new URL('/api/health', url).href);
    check(bare.status() === 401, `the API refuses a request without the token (${bare.status()})`);
    check(await page.evaluate(() => sessionStorage.getItem('ftsmc-studio-token')) === token, 'the page keeps the token in sessionStorage');
  }
  const presets = await page.$$eval('#preset option', os => os.map(o => o.value).filter(Boolean));
  check(presets.length > 0, `the preset list has entries (${presets.join(', ')})`);
  const preset = presets.includes('matched') ? 'matched' : presets[0];
  await page.selectOption('#preset', preset);
  const a = await page.inputValue('textarea[name="plant.A"]');
  check(a.trim().length > 0, `preset ${preset} filled the A matrix (${a})`);

  // A bad matrix: the error appears next to its field.
  await page.fill('textarea[name="plant.B"]', '[0; 1]');
  await page.click('#btn-design');
  const err = page.locator('[data-field="plant.B"] .field-error');
  await err.waitFor({ state: 'visible', timeout: 30_000 });
  check((await err.textContent()).includes('plant.B'), `the error is shown next to plant.B: ${await err.textContent()}`);
  await page.selectOption('#preset', '');
  await page.selectOption('#preset', preset);

  // The stand-alone delay analysis (POST /api/delay).
  check(await page.isHidden('#sec-delay'), 'no design delay chart is shown before a design');
  const delayField = name => `#delay-form [name="${name}"]`;
  check(await page.inputValue(delayField('A')) === '[-2 0; 0 -0.9]' && await page.inputValue(delayField('Ad')) === '[-1 0; -1 -1]',
    'the delay analysis is preloaded with the classic plant A = [-2 0; 0 -0.9], Ad = [-1 0; -1 -1]');
  // Its errors land next to the field the problem names.
  for (const [fieldName, bad, good, says] of [['Ad', '[-1 0 0; -1 -1 0]', '[-1 0; -1 -1]', '2×2'], ['tau_d', '1.5', '0', '[0, 1)']]) {
    await page.fill(delayField(fieldName), bad);
    const answered = page.waitForResponse(r => r.request().method() === 'POST' && new URL(r.url()).pathname === '/api/delay', { timeout: 60_000 });
    await page.click('#btn-delay');
    check((await answered).status() === 422, `the delay analysis with ${fieldName} = ${bad} is refused (422)`);
    const slot = page.locator(`#delay-form [data-field="${fieldName}"] .field-error`);
    await slot.waitFor({ state: 'visible', timeout: 30_000 });
    const said = await slot.textContent();
    check(said.startsWith(`${fieldName}:`) && said.includes(says), `the error is shown next to the delay form's ${fieldName}: ${said}`);
    check(await page.$eval('#delay-error', e => e.hidden) && await page.$$eval('#delay-form .field-error', es => es.filter(e => e.textContent).length) === 1,
      'only that field shows an error');
    await page.fill(delayField(fieldName), good);
  }
  // The classic plant as preloaded, then Gu's plant typed in: the page's request, the API's
  // answer to the same body fetched here, and the chart drawn.
  const analyseDelays = async (name, fields, body) => {
    for (const [k, v] of Object.entries(fields)) await page.fill(delayField(k), v);
    const sentRequest = page.waitForRequest(r => r.method() === 'POST' && new URL(r.url()).pathname === '/api/delay', { timeout: 60_000 });
    const answered = page.waitForResponse(r => r.request().method() === 'POST' && new URL(r.url()).pathname === '/api/delay', { timeout: 180_000 });
    await page.click('#btn-delay');
    const sent = (await sentRequest).postDataJSON();
    check(sortedJson(sent) === sortedJson(body), `${name}: the page sends ${JSON.stringify(sent)}`);
    check((await answered).status() === 200, `${name}: POST /api/delay from the page answered 200`);
    await page.waitForSelector('#delay-output[data-state="done"], #delay-output[data-state="error"]', { state: 'attached', timeout: 60_000 });
    check(await page.getAttribute('#delay-output', 'data-state') === 'done', `${name}: the chart is drawn, not an error (${await page.textContent('#delay-error')})`);
    const independent = await page.request.post(new URL('/api/delay', url).href, { data: body, timeout: 180_000, headers: auth });
    check(independent.ok(), `${name}: POST /api/delay fetched by the test answered ${independent.status()}`);
    const chart = await independent.json();
    const px = checkDelayChart(name, await page.evaluate(readDelayChart, '#delay-output'), chart, undefined);
    return { chart, px, shown: await page.evaluate(readDelayChart, '#delay-output') };
  };
  const classic = await analyseDelays('classic plant', {},
    { A: '[-2 0; 0 -0.9]', Ad: '[-1 0; -1 -1]', tau_d: 0, d_cap: 10, tol_secs: 0.001, grid: 40 });
  check(classic.chart.exact.applies && classic.chart.certified.length >= 2, `classic plant: an exact map and ${classic.chart.certified.length} criteria`);
  const delayPng = await page.locator('#delay-output .dc-svg').screenshot({ animations: 'disabled', caret: 'hide' });
  const gu = await analyseDelays("Gu's plant", { A: '[0 1; -2 0.1]', Ad: '[0 0; 1 0]', d_cap: '3' },
    { A: '[0 1; -2 0.1]', Ad: '[0 0; 1 0]', tau_d: 0, d_cap: 3, tol_secs: 0.001, grid: 40 });
  const guFirst = gu.chart.exact.stable_intervals[0];
  check(guFirst && Math.abs(guFirst[0] - 0.1002) < 5e-4, `Gu's plant: the API's first stable interval starts at ${guFirst?.[0]} ≈ 0.1002 s`);
  const guLeft = gu.shown.rows[0].intervals[0]?.left;
  check(guLeft - gu.px(0) >= 0.025 * (gu.px(3) - gu.px(0)), `Gu's plant: the exact row starts away from 0 (${(guLeft - gu.px(0)).toFixed(1)} px right of d = 0)`);

  // Through the form, a job long enough to show progress and with every run visible in every
  // plot: the second scenario random (Σ piecewise, ζ random) instead of adversarial, 2 Monte
  // Carlo runs per scenario with spread initial states (seed 7; FTSMC_BROWSER_MC_SEED tries
  // another — the plot checks below accept a run overdrawn by later runs on the same curve),
  // a 4 s horizon at a 5 µs step (6 runs × 800 000 steps, about 1.5 s on 2 idle cores).
  await page.selectOption('#scenarios tr:nth-child(2) .sc-uncertainty', 'random_piecewise');
  await page.selectOption('#scenarios tr:nth-child(2) .sc-disturbance', 'random');
  await page.fill('input[name="simulation.monte_carlo.runs"]', '2');
  await page.fill('input[name="simulation.monte_carlo.seed"]', process.env.FTSMC_BROWSER_MC_SEED || '7');
  await page.fill('input[name="simulation.monte_carlo.x0_spread"]', '0.5');
  await page.fill('input[name="simulation.horizon"]', '4');
  await page.fill('input[name="simulation.step"]', '0.000005');

  const scenarioRows = await page.$$eval('#scenarios tr', rows => rows.length);

  // Record every state the progress bar and its text go through.
  await page.evaluate(() => {
    window.__progress = [];
    const bar = document.getElementById('progress-bar');
    const text = document.getElementById('progress-text');
    const record = () => window.__progress.push({ width: bar.style.width, text: text.textContent });
    new MutationObserver(record).observe(bar, { attributes: true, attributeFilter: ['style'] });
    new MutationObserver(record).observe(text, { childList: true, characterData: true, subtree: true });
  });

  // Design & simulate (a background job); the job id is read off the network response.
  const created = page.waitForResponse(r => r.request().method() === 'POST' && new URL(r.url()).pathname === '/api/jobs', { timeout: 60_000 });
  await page.click('#btn-simulate');
  const createdResponse = await created;
  check(createdResponse.status() === 202, `POST /api/jobs answered ${createdResponse.status()}`);
  const jobId = (await createdResponse.json()).id;
  await page.waitForSelector('#progress-wrap:not([hidden])', { timeout: 30_000 });
  // The results, or an error box (a failed job, or a rendering exception the page caught).
  await page.waitForSelector('#sec-metrics:not([hidden]), #form-error:not([hidden])', { timeout: 300_000 });
  const formError = await page.$eval('#form-error', e => (e.hidden ? null : e.textContent));
  check(formError === null, `the job's results are shown, not an error (${formError})`);
  const progressText = await page.textContent('#progress-text');
  check(progressText.startsWith('done'), `the progress bar reports completion (${progressText})`);
  check((await page.getAttribute('#progress-bar', 'style')).includes('width: 100%'), 'the progress bar is full');

  const states = await page.evaluate(() => window.__progress);
  const widths = states.map(s => parseFloat(s.width)).filter(Number.isFinite);
  const between = [...new Set(widths.filter(w => w > 0 && w < 100))];
  const shownPath = widths.filter((w, i) => i === 0 || w !== widths[i - 1]);
  check(between.length >= 2, `the progress bar went through ${between.length} intermediate states (${shownPath.join(' → ')} %)`);
  check(widths.every((w, i) => i === 0 || w >= widths[i - 1]), 'the progress bar never moved back');
  const counts = states.map(s => /^running: (\d+) \/ (\d+) runs$/.exec(s.text)).filter(Boolean).map(m => `${m[1]}/${m[2]}`);
  const partial = [...new Set(counts)].filter(c => { const [d, t] = c.split('/').map(Number); return d > 0 && d < t; });
  check(partial.length >= 2, `the progress text showed ${partial.length} partial run counts (${[...new Set(counts)].join(', ')})`);

  // The job's JSON, fetched independently of the page.
  const statusResponse = await page.request.get(new URL(`/api/jobs/${jobId}`, url).href, { headers: auth });
  check(statusResponse.ok(), `GET /api/jobs/${jobId} answered ${statusResponse.status()}`);
  const status = await statusResponse.json();
  check(status.state === 'succeeded', `the job ${jobId} succeeded`);
  const result = status.result;
  const design = result.design;
  const runs = result.runs;
  check(Array.isArray(runs) && runs.length === 2 * scenarioRows && status.total_runs === runs.length, `the job ran ${runs?.length} runs (${scenarioRows} scenarios × 2 Monte Carlo runs)`);
  check(progressText.includes(`${status.total_runs} runs`), `the progress text names the job's ${status.total_runs} runs`);

  // Verdict and every listed reason.
  const verdict = await page.$eval('#verdict .verdict', v => ({
    ok: v.classList.contains('ok'),
    text: v.textContent,
    reasons: Array.from(v.querySelectorAll('li'), li => ({ id: li.querySelector('code')?.textContent, text: li.textContent })),
  }));
  check(verdict.ok === (design.valid === true), `the verdict box is ${verdict.ok ? 'ok' : 'bad'}; the API says valid = ${design.valid}`);
  check(verdict.text.includes(design.valid ? 'Valid design' : design.verdict === 'undecided' ? 'Undecided' : 'Not valid'), `the verdict reads "${verdict.text.split('\n')[0].slice(0, 80)}"`);
  check(JSON.stringify(verdict.reasons.map(r => r.id)) === JSON.stringify((design.reasons || []).map(r => r.id)),
    `the verdict lists the API's failed conditions (${verdict.reasons.map(r => r.id).join(', ') || 'none'})`);
  (design.reasons || []).forEach((r, i) => {
    if (r.margin === null || r.margin === undefined) return;
    const m = /\(margin ([^)]+)\)\s*$/.exec(verdict.reasons[i].text);
    checkShown(m?.[1], r.margin, 4, `margin of failed condition ${r.id}`);
  });

  // Assumptions: mark and margin per row.
  const assumptions = await page.$$eval('#assumptions-table tbody tr', rows => rows.map(r => Array.from(r.cells, c => c.textContent)));
  check(assumptions.length === design.assumptions.length, `the assumption table has the API's ${design.assumptions.length} rows`);
  design.assumptions.forEach((x, i) => {
    const [mark, id, margin] = assumptions[i];
    check(id === x.id && mark === (x.ok ? '✓' : '✗'), `assumption ${x.id} is shown ${mark}`);
    checkShown(margin, x.margin, 4, `assumption ${x.id} margin`);
  });

  // Gains: used, derived bound, paper bound, difference.
  const gains = await page.$$eval('#gains tbody tr', rows => rows.map(r => Array.from(r.cells, c => c.textContent)));
  check(JSON.stringify(gains.map(g => g[0])) === '["k1","k2","k3","k4"]', `the gain table lists ${gains.map(g => g[0]).join(', ')}`);
  const g = design.gains;
  for (const [k, used, derived, paper, diff] of gains) {
    checkShown(used, g[k], 5, `gain ${k} used`);
    checkShown(derived, g.bounds_derived?.[k], 5, `gain ${k} derived bound`);
    checkShown(paper, g.bounds_paper?.[k], 5, `gain ${k} paper bound`);
    checkShown(diff, g.difference?.[k], 4, `gain ${k} derived − paper`);
  }
  const notes = await page.textContent('#gains-notes');
  const nm = /^rule: (\S+), margin (\S+), km effective (\S+?)\. /.exec(notes);
  check(nm && nm[1] === g.rule, `the gain rule shown is ${nm?.[1]}; the API says ${g.rule}`);
  checkShown(nm[2], g.margin, 4, 'gain margin');
  checkShown(nm[3], g.k_m_effective, 4, 'km effective');

  // LMI table: verdict, margin t*, certificate λmax, status; h* of the delay-dependent row.
  const lmi = await page.$$eval('#lmi-table tbody tr', rows => rows.map(r => Array.from(r.cells, c => c.textContent)));
  const dd = design.sliding?.delay_dependent;
  const lmiExpected = [
    ['observer (17), corrected', design.observer?.lmi],
    ['sliding mode (37), corrected', design.sliding?.paper],
    ['sliding mode, delay-independent LK', design.sliding?.lk_delay_independent],
    ['sliding mode, delay-dependent', dd?.result],
  ].filter(([, r]) => r);
  check(lmi.length === lmiExpected.length, `the LMI table has ${lmi.length} rows; the API has ${lmiExpected.length} results`);
  lmiExpected.forEach(([label, r], i) => {
    const [criterion, verdictText, margin, certificate, , statusText] = lmi[i];
    check(criterion.startsWith(label), `LMI row ${i + 1} is "${criterion}"`);
    const feasibleShown = verdictText === 'feasible' ? true : /^(not feasible|infeasible)$/.test(verdictText) ? false : /^undecided/.test(verdictText) ? null : 'unreadable';
    check(feasibleShown === (r.feasible ?? null), `${label}: shown "${verdictText}", the API says feasible = ${r.feasible}`);
    checkShown(margin, r.margin, 4, `${label}: margin t*`);
    if (r.certificate_max_eig !== null && r.certificate_max_eig !== undefined) {
      const cm = /λmax = (\S+)$/.exec(certificate);
      checkShown(cm?.[1], r.certificate_max_eig, 4, `${label}: certificate λmax`);
      check(certificate.startsWith(r.certificate_agrees ? 'agrees' : 'DISAGREES'), `${label}: the certificate check reads "${certificate}"`);
    }
    check(statusText === r.status, `${label}: status ${statusText}`);
    if (label === 'sliding mode, delay-dependent') {
      const hm = /h\* = (\S+) s/.exec(criterion);
      checkShown(hm?.[1], dd.h_max, 4, 'delay-dependent h*');
    }
  });

  // The design's delay charts: the sliding motion and the observer error, against the job's
  // JSON, with the form's d̄ marked.
  check(await page.isVisible('#sec-delay'), 'the delay charts section is shown after "Design & simulate"');
  const dBar = Number(await page.inputValue('input[name="plant.delay.max"]'));
  for (const [sel, chart, name] of [['#delay-sliding', design.sliding?.delay_chart, 'design: sliding motion'], ['#delay-observer', design.observer?.delay_chart, 'design: observer error']]) {
    check(chart && Array.isArray(chart.certified), `${name}: the report has a delay chart (${chart?.certified?.length} criteria)`);
    checkDelayChart(name, await page.evaluate(readDelayChart, sel), chart, dBar);
  }

  // Batch metrics: one row per run, every numeric column.
  const headers = await page.$$eval('#metrics-table thead th', hs => hs.map(h => h.textContent));
  const cells = await page.$$eval('#metrics-table tbody tr', rows => rows.map(r => Array.from(r.cells, c => c.textContent)));
  check(cells.length === runs.length, `the metrics table has ${cells.length} rows; the job has ${runs.length} runs`);
  const metricColumns = {
    '‖σ(0)‖': r => r.metrics.sigma0_norm,
    'reaching time': r => r.metrics.reaching_time,
    'bound ‖σ(0)‖/α': r => r.metrics.reaching_time_bound,
    'within bound': r => r.metrics.reached_within_bound,
    'max ‖e‖/η': r => r.metrics.max_e_over_eta,
    'max ‖z‖': r => r.metrics.max_z_norm,
    '‖x(T)‖': r => r.metrics.final_x_norm,
    'peak ‖x‖/‖x(0)‖': r => r.metrics.peak_ratio,
    '2 % settling': r => r.metrics.settling_time,
    'peak ‖u‖': r => r.metrics.peak_u,
    '∫‖u‖²': r => r.metrics.control_energy,
    'chattering': r => r.metrics.chattering_index,
    'outside theory': r => r.outside_theory,
  };
  for (const h of ['run', ...Object.keys(metricColumns), 'diverged']) check(headers.includes(h), `the metrics table has a "${h}" column`);
  let compared = 0;
  runs.forEach((r, i) => {
    const row = Object.fromEntries(headers.map((h, j) => [h, cells[i][j]]));
    check(Number(row.run) === r.index, `metrics row ${i} is run ${r.index}`);
    for (const [h, f] of Object.entries(metricColumns)) {
      if (!shows(row[h], f(r), 4)) checkShown(row[h], f(r), 4, `run ${r.index} ${h}`);
      compared++;
    }
    const dv = r.diverged ? /^at (\S+) s$/.exec(row.diverged) : null;
    check(r.diverged ? dv && shows(dv[1], r.diverged_at, 4) : row.diverged === 'no', `run ${r.index} diverged: shown "${row.diverged}", the API says ${r.diverged}`);
  });
  check(compared === runs.length * Object.keys(metricColumns).length, `all ${compared} metric cells equal the API's values to the digits shown`);
  const summary = await page.textContent('#summary');
  const s = result.summary;
  const sm = /^(\d+) runs; reached the band: (\S+) %(?:; within ‖σ\(0\)‖\/α: (\S+) %)?; diverged: (\d+); outside theory: (\d+)(?: \((.*)\))?$/.exec(summary);
  check(sm && Number(sm[1]) === s.runs && Number(sm[4]) === s.diverged && Number(sm[5]) === s.outside_theory, `the summary "${summary}" counts runs, diverged and outside-theory as the API does`);
  // Per assumption, the runs breaking it (only the non-zero counts are listed).
  const symbol = { e0: 'e0', beta: 'β', epsilon: 'ε', gamma: 'γ' };
  const listed = Object.fromEntries((sm[6] || '').split(', ').filter(Boolean).map(part => { const m = /^(\S+) broken in (\d+)$/.exec(part); return m ? [m[1], Number(m[2])] : [part, NaN]; }));
  for (const [a, c] of Object.entries(s.assumption_violations)) {
    check((listed[symbol[a]] ?? 0) === c, `the summary lists ${c} run(s) breaking ${a} ("${summary}")`);
  }
  // Each run's row names the assumptions it broke, with the observed and assumed values.
  runs.forEach((r, i) => {
    const cell = cells[i][headers.indexOf('assumptions broken')];
    if (r.assumption_violations.length === 0) check(cell === 'none', `run ${r.index} breaks no assumption: "${cell}"`);
    for (const v of r.assumption_violations) check(cell.includes(`${symbol[v.assumption]}: `), `run ${r.index}'s row names ${v.assumption}: "${cell}"`);
  });
  checkShown(sm[2], 100 * s.reached_fraction, 3, 'summary: reached the band (%)');
  // Runs outside the theory are stated in the verdict area, in the API's words.
  const note = await page.$eval('#verdict', v => v.querySelector('#theory-note')?.textContent ?? null);
  if (s.outside_theory > 0) check(note !== null && result.theory_note && note.includes(result.theory_note), `the verdict area states why ${s.outside_theory} run(s) are outside the theory: "${note}"`);
  else check(note === null && !result.theory_note, 'no outside-theory note when every run is covered');
  if (s.reached_within_bound_fraction !== null && s.reached_within_bound_fraction !== undefined) checkShown(sm[3], 100 * s.reached_within_bound_fraction, 3, 'summary: within the bound (%)');

  // Plots: what is drawn on each canvas.
  const legend = await page.$$eval('#plots-legend .swatch', ss => ss.map(s => getComputedStyle(s).backgroundColor));
  const shown = Math.min(runs.length, legend.length);
  check(legend.length === runs.length && new Set(legend).size === runs.length, `the legend has ${legend.length} distinct swatches for ${runs.length} runs`);
  const swatches = legend.map(c => c.match(/\d+/g).slice(0, 3).map(Number));
  for (const [id, name] of [['plot-sigma', 'σ'], ['plot-x', 'x'], ['plot-u', 'u'], ['plot-e', '‖e‖/η']]) {
    const p = await page.evaluate(analysePlot, [id, swatches]);
    check(!p.error, p.error || `the ${name} plot reports its plot area ${p.area.join(' ')}`);
    const [, ay, aw, ah] = p.area;
    check(p.series >= 2 * aw, `the ${name} plot has ${p.series} series pixels (at least 2 per column of the ${aw} px plot area)`);
    check(p.outside === 0, `the ${name} plot draws no series pixel outside its axes (${p.outside} outside)`);
    check(p.covered >= 0.97 * aw, `the ${name} plot's series span the time axis (${p.covered} of ${aw} columns)`);
    const top = (p.minY - ay) / ah, bottom = (ay + ah - 1 - p.maxY) / ah;
    check(top > 0.01 && top < 0.1 && bottom > 0.01 && bottom < 0.1,
      `the ${name} plot is scaled to its data: the series reach to ${(100 * top).toFixed(1)} % of the top and ${(100 * bottom).toFixed(1)} % of the bottom of the plot area (5 % padding)`);
    // Every run's colour is visible (≥ 20 pixels), unless runs drawn after it pass within
    // 2.5 px of its curve (at this plot's scale) at all but 5 % of its samples: then it is
    // overdrawn, not missing.
    const series = { 'plot-sigma': r => r.traces.sigma, 'plot-x': r => r.traces.x, 'plot-u': r => r.traces.u, 'plot-e': r => r.traces.e_norm.map((e, k) => [e / r.traces.eta[k]]) }[id];
    const values = runs.slice(0, shown).map(r => series(r).map(v => (Array.isArray(v) ? v : [v])));
    const flat = values.flat(2).filter(Number.isFinite);
    const pxPerUnit = ah / (1.1 * Math.max(1e-300, Math.max(...flat) - Math.min(...flat)));
    const near = (i, j, k) => values[j].length === values[i].length && values[i][k].every((x, c) => Math.abs(x - values[j][k][c]) * pxPerUnit <= 2.5);
    const overdrawn = i => values[i].filter((_, k) => !values.some((__, j) => j > i && near(i, j, k))).length <= 0.05 * values[i].length;
    const missing = p.perColour.map((n, i) => (n >= 20 || overdrawn(i) ? null : i)).filter(i => i !== null);
    check(missing.length === 0, `the ${name} plot shows every run's colour or overdraws it with a run on the same curve (pixels per legend colour: ${p.perColour.join(', ')}; at least 20 each; missing runs: ${missing.join(', ') || 'none'})`);
  }

  // The transient metrics are drawn: per run ‖x‖/‖x(0)‖, a settling-time line (when it
  // settled) and a peak-ratio dash, plus the 2 % band.
  const tp = await page.$eval('#plot-transient', c => ({ series: Number(c.dataset.series), points: Number(c.dataset.points) }));
  const drawn = runs.slice(0, shown);
  const wantSeries = drawn.reduce((n, r) => n + 1 + (r.metrics.settling_time !== null ? 1 : 0) + (r.metrics.peak_ratio !== null ? 1 : 0), 0) + 1;
  const wantPoints = drawn.reduce((n, r) => n + r.traces.t.length, 0);
  check(tp.series === wantSeries && tp.points >= wantPoints, `the transient plot draws ${tp.series} series (want ${wantSeries}: ‖x‖/‖x(0)‖, settling and peak marks per run, the 2 % band) over ${tp.points} points (≥ ${wantPoints})`);

  // The recording link downloads a Rerun file.
  const href = await page.getAttribute('#download-rrd', 'href');
  if (token) {
    // A plain link cannot send the token: the page links the result's signed URL, which
    // names the same recording and carries no token.
    check(/^\/api\/recordings\/[0-9a-f]{32}\.rrd\?expires=\d+&sig=[0-9a-f]{64}$/.test(href) && !href.includes(token), `the recording link is a signed link without the token: ${href}`);
    check(href.split('?')[0] === `${result.recording}.rrd`, `the signed link names the job's recording (${result.recording})`);
  } else {
    check(/^\/api\/recordings\/[0-9a-f]{32}$/.test(href), `the recording link points at ${href}`);
    check(href === result.recording, `the recording link is the job's recording (${result.recording})`);
  }
  const [download] = await Promise.all([page.waitForEvent('download', { timeout: 60_000 }), page.click('#download-rrd')]);
  const saved = path.join(downloadsDir, download.suggestedFilename());
  await download.saveAs(saved);
  const rrd = fs.readFileSync(saved);
  check(download.suggestedFilename().endsWith('.rrd'), `the download is named ${download.suggestedFilename()}`);
  check(rrd.length > 1000 && rrd.subarray(0, 4).toString('latin1') === 'RRF2', `the downloaded recording has ${rrd.length} bytes and starts with the Rerun magic (${JSON.stringify(rrd.subarray(0, 4).toString('latin1'))})`);

  // "Open in viewer": the studio's own Rerun 0.36.3 web viewer on this job's recording. It
  // needs WebGL, which this page's browser has switched off (--disable-gpu keeps its
  // screenshots stable), so a second browser with SwiftShader's software WebGL opens the
  // link; &renderer=webgl skips the viewer's WebGPU attempt. How the test knows the viewer
  // loaded the recording (from the 0.36 sources): index.html keeps its wasm-bindgen WebHandle
  // in a closure, but polls handle.has_panicked() every second, so a wrapper on that prototype
  // method captures the handle; get_active_recording_id(), get_active_timeline(id) and
  // get_timeline_time_range(id, timeline) (crates/viewer/re_viewer/src/web.rs) then name the
  // open recording and its time range, which must span the job's horizon on the "time"
  // timeline (the recording's, in ns).
  const viewerHref = await page.getAttribute('#open-viewer', 'href');
  const viewerUrl = new URL(viewerHref, url);
  const rrdInViewer = viewerUrl.searchParams.get('url');
  check(rrdInViewer && new URL(rrdInViewer).pathname === `${result.recording}.rrd`, `"Open in viewer" opens the job's recording (${rrdInViewer})`);
  if (token) check(!viewerHref.includes(token) && /[?&]sig=[0-9a-f]{64}/.test(viewerHref), `the viewer link is signed and carries no token: ${viewerHref}`);
  const gl = await chromium.launch({ executablePath, headless: true,
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist', '--disable-background-networking', '--no-first-run'] });
  try {
    const vp = await gl.newPage({ viewport: { width: 1280, height: 800 } });
    viewerUrl.searchParams.set('renderer', 'webgl');
    const viewerResp = await vp.goto(viewerUrl.href, { waitUntil: 'load' });
    check(viewerResp.status() === 200, `the viewer page answers 200 (${viewerResp.status()})`);
    const wasm = await vp.request.head(new URL('/viewer/re_viewer_bg.wasm', url).href);
    check(wasm.headers()['content-type'] === 'application/wasm', `the viewer's wasm is served as application/wasm (${wasm.headers()['content-type']})`);
    await vp.waitForFunction(() => typeof wasm_bindgen !== 'undefined' && wasm_bindgen.WebHandle, null, { timeout: 120_000 });
    await vp.evaluate(() => {
      const P = wasm_bindgen.WebHandle.prototype, original = P.has_panicked;
      P.has_panicked = function () { window.__studioHandle = this; return original.call(this); };
    });
    const seen = await (await vp.waitForFunction(() => {
      const h = window.__studioHandle;
      if (!h || h.has_panicked()) return null;
      const id = h.get_active_recording_id();
      const timeline = id && h.get_active_timeline(id);
      const range = timeline && h.get_timeline_time_range(id, timeline);
      return range && range.max > range.min ? { id, timeline, min: Number(range.min), max: Number(range.max) } : null;
    }, null, { timeout: 180_000, polling: 500 })).jsonValue();
    const horizonNs = result.settings.end_time * 1e9;
    check(seen.timeline === 'time' && Math.abs(seen.max - seen.min - horizonNs) <= 1e-6 * horizonNs,
      `the viewer loaded recording ${seen.id}: timeline "${seen.timeline}" spans ${(seen.max - seen.min) / 1e9} s, the job's horizon ${result.settings.end_time} s`);
    await vp.screenshot({ path: shot.replace(/\.png$/, '-viewer.png') });
  } finally {
    await gl.close();
  }

  // Screenshots: the whole page as the artifact; compared with the references, the form
  // column as the preset and the edits above fill it, and the plots section. (Not the whole
  // page: its height and text follow the design report — a new warning or LMI row moves
  // everything below it — and those are checked against the JSON above.)
  fs.mkdirSync(path.dirname(shot), { recursive: true });
  // The form column scrolls on its own (it was scrolled to the plant.B error): top it.
  await page.evaluate(() => { window.scrollTo(0, 0); document.getElementById('form').scrollTop = 0; });
  await page.mouse.move(0, 0);
  await page.screenshot({ path: shot, fullPage: true });
  console.log(`screenshot saved to ${shot}`);
  const still = { animations: 'disabled', caret: 'hide' };
  const views = {
    form: { png: await page.locator('#form').screenshot(still), cell: 4, meanLimit: 1.5, cellLimit: 0.015 },
    plots: { png: await page.locator('#sec-plots').screenshot(still), cell: 4, meanLimit: 1.5, cellLimit: 0.015 },
    delay: { png: delayPng, cell: 4, meanLimit: 1.5, cellLimit: 0.015 },
  };
  const lab = await context.newPage();
  await lab.setContent('<!doctype html><title>thumbnails</title>');
  for (const [name, v] of Object.entries(views)) {
    const refPath = path.join(referenceDir, `${name}.png`);
    if (!updateReference) check(fs.existsSync(refPath), `the reference ${refPath} exists (FTSMC_UPDATE_BROWSER_REFERENCE=1 writes it)`);
    else {
      fs.mkdirSync(referenceDir, { recursive: true });
      const t = await lab.evaluate(thumbnail, { b64: v.png.toString('base64'), cell: v.cell });
      fs.writeFileSync(refPath, Buffer.from(t.png, 'base64'));
      console.log(`reference written: ${refPath} (${t.cols}×${t.rows} cells of ${v.cell} px, from ${t.W}×${t.H})`);
      continue;
    }
    const ref = await lab.evaluate(thumbnail, { b64: fs.readFileSync(refPath).toString('base64'), cols: 0, rows: 0 });
    const cur = await lab.evaluate(thumbnail, { b64: v.png.toString('base64'), cols: ref.W, rows: ref.H });
    const aspectRef = ref.W / ref.H, aspectCur = cur.W / cur.H;
    check(Math.abs(aspectCur / aspectRef - 1) < 0.015, `the ${name} screenshot (${cur.W}×${cur.H}) has the reference's proportions (${ref.W}×${ref.H} cells of ${v.cell} px)`);
    let sum = 0, off = 0;
    const diff = cur.gray.map((c, i) => Math.abs(c - ref.gray[i]));
    for (const dlt of diff) { sum += dlt; if (dlt > 40) off++; }
    const mean = sum / diff.length, offFraction = off / diff.length;
    fs.writeFileSync(shot.replace(/\.png$/, `-${name}-thumb.png`), Buffer.from(cur.png, 'base64'));
    check(mean <= v.meanLimit && offFraction <= v.cellLimit,
      `the ${name} screenshot matches ${path.relative(process.cwd(), refPath)}: mean |Δgray| ${mean.toFixed(2)} ≤ ${v.meanLimit}, cells off by > 40: ${(100 * offFraction).toFixed(2)} % ≤ ${100 * v.cellLimit} %`);
  }
  await lab.close();

  // The trade-off example's default design, pinned for the side-by-side comparison below.
  await page.selectOption('#preset', 'tradeoff');
  const [pinResp] = await Promise.all([
    page.waitForResponse(r => r.url().endsWith('/api/design') && r.request().method() === 'POST', { timeout: 120_000 }),
    page.click('#btn-design'),
  ]);
  const pinnedReport = await pinResp.json();
  // The export buttons: the CVXPY script of the design in the form, saved under the name the
  // server gives, holding one data entry per LMI the design reports.
  const [pyDownload] = await Promise.all([page.waitForEvent('download', { timeout: 120_000 }), page.click('#btn-export-cvxpy')]);
  const pyPath = path.join(downloadsDir, pyDownload.suggestedFilename());
  await pyDownload.saveAs(pyPath);
  const py = fs.readFileSync(pyPath, 'utf8');
  const lmiCount = 3 + (pinnedReport.sliding.delay_dependent ? 1 : 0)
    + (pinnedReport.observer.delay_chart?.certified ?? []).filter(c => c.result.status !== 'unsolved').length
    + (pinnedReport.sliding.delay_chart?.certified ?? []).filter(c => c.result.status !== 'unsolved').length;
  check(/^Trade-off_[A-Za-z0-9_-]*_lmis\.py$/.test(pyDownload.suggestedFilename()) && py.startsWith('#!/usr/bin/env python3') && py.split('json.loads(r"""').length - 1 === lmiCount,
    `"CVXPY script" saves ${pyDownload.suggestedFilename()} with ${py.split('json.loads(r"""').length - 1} LMIs (the design reports ${lmiCount})`);
  await page.click('#btn-pin');
  check(await page.isHidden('#sec-compare'), 'one design pinned and the same one shown: no comparison yet');

  // The Pareto set of output surfaces: one point per candidate with a rate, the default
  // choice ringed; clicking a point designs with exactly that F (route "given").
  const [surfResp] = await Promise.all([
    page.waitForResponse(r => r.url().endsWith('/api/surfaces') && r.request().method() === 'POST', { timeout: 120_000 }),
    page.click('#btn-surfaces'),
  ]);
  const set = await surfResp.json();
  await page.waitForSelector('#sec-pareto:not([hidden]) .pareto-point', { timeout: 30_000 });
  const points = await page.$$eval('#pareto .pareto-point', ps => ps.map(p => Number(p.getAttribute('data-index'))));
  const withRate = set.candidates.map((c, i) => [c, i]).filter(([c]) => c.observer_rate !== null).map(([, i]) => i);
  check(set.candidates.length >= 3 && JSON.stringify(points) === JSON.stringify(withRate), `the scatter draws the ${withRate.length} candidates with a rate (drawn: ${points.length})`);
  check(await page.$$eval('#pareto .pareto-chosen', cs => cs.length) === (set.chosen === null ? 0 : 1), 'the default choice is ringed');
  const paretoShot = shot.replace(/\.png$/, '-pareto.png');
  await page.locator('#sec-pareto').screenshot({ path: paretoShot });
  // The README's picture of the trade-off example's set (docs/pareto.png) is this screenshot.
  if (updateReference) fs.copyFileSync(paretoShot, path.join(here, '..', '..', 'docs', 'pareto.png'));
  // The last one drawn besides the default (nothing is drawn over it, so a real click reaches it).
  const pick = set.candidates.map((c, i) => [c, i]).filter(([c, i]) => i !== set.chosen && c.valid && c.observer_rate !== null).map(([, i]) => i).pop() ?? -1;
  check(pick >= 0, 'a valid candidate besides the default to click');
  const [designResp] = await Promise.all([
    page.waitForResponse(r => r.url().endsWith('/api/design') && r.request().method() === 'POST', { timeout: 120_000 }),
    page.click(`#pareto .pareto-point[data-index="${pick}"]`),
  ]);
  const sent = designResp.request().postDataJSON();
  const shownDesign = await designResp.json();
  const want = set.candidates[pick].F;
  const sameF = (a, b) => a.length === b.length && a.every((r, i) => r.every((x, j) => Math.abs(x - b[i][j]) <= 1e-12 * Math.max(1, Math.abs(b[i][j]))));
  check(sent.surface && sent.surface.route === 'given' && sameF(sent.surface.F, want), `clicking point ${pick} designs with surface.route "given" and its F (${JSON.stringify(sent.surface)})`);
  check(sameF(shownDesign.surface.F, want), `the design shown uses that F: ${JSON.stringify(shownDesign.surface.F)} vs ${JSON.stringify(want)}`);
  await page.waitForFunction(() => /route given/.test(document.querySelector('#surface')?.textContent || ''), null, { timeout: 30_000 });
  check(true, 'the surface section shows the given route');

  // Side by side: the pinned default design against the clicked one, every gain and the
  // spectrum as each API response says.
  await page.waitForSelector('#sec-compare:not([hidden])', { timeout: 30_000 });
  const cmp = await page.$$eval('#compare-table tbody tr', rs => Object.fromEntries(rs.map(r => [r.dataset.row, [r.cells[1].textContent.replace(/ [◀▶]$/, ''), r.cells[2].textContent.replace(/ [◀▶]$/, '')]])));
  for (const k of ['k1', 'k2', 'k3', 'k4']) {
    checkShown(cmp[k]?.[0], pinnedReport.gains[k], 4, `comparison, pinned ${k}`);
    checkShown(cmp[k]?.[1], shownDesign.gains[k], 4, `comparison, shown ${k}`);
  }
  checkShown(cmp['observer rate λ (1/s)']?.[0], pinnedReport.observer.rate, 4, 'comparison, pinned observer rate');
  checkShown(cmp['observer rate λ (1/s)']?.[1], shownDesign.observer.rate, 4, 'comparison, shown observer rate');
  const eigCount = t => (t || '').split(', ').filter(Boolean).length;
  check(eigCount(cmp['eig J']?.[0]) === pinnedReport.surface.eig_J.length && eigCount(cmp['eig J']?.[1]) === shownDesign.surface.eig_J.length, `comparison lists both spectra (${JSON.stringify(cmp['eig J'])})`);
  check(cmp['F'] && cmp['F'][0] !== cmp['F'][1], `the two columns are different surfaces (${JSON.stringify(cmp['F'])})`);
  check(Object.keys(cmp).some(r => r.startsWith('certified delay')), `the comparison has certified-delay rows (${Object.keys(cmp).join('; ')})`);

  // History: the job and the page's designs are kept; the result's address (#/job/{id})
  // survives a reload, which reopens the job's result from the store.
  const [histResp] = await Promise.all([
    page.waitForResponse(r => new URL(r.url()).pathname === '/api/history', { timeout: 30_000 }),
    page.click('#btn-history'),
  ]);
  const hist = await histResp.json();
  await page.waitForSelector('#sec-history:not([hidden])');
  const histRows = await page.$$eval('#history-table tbody tr', rs => rs.map(r => [r.dataset.id, r.dataset.kind]));
  check(hist.items.some(i => i.id === jobId && i.kind === 'job' && i.state === 'succeeded'), `the history lists the job ${jobId}`);
  check(hist.items.some(i => i.kind === 'design'), 'the history lists the designs made on the page');
  check(histRows.length === hist.items.length && histRows.every(([id], i) => id === hist.items[i].id), `the history table shows the ${hist.items.length} items in the API's order`);
  check(page.url().endsWith(`#/job/${jobId}`), `the address names the job's result (${page.url()})`);
  await page.reload({ waitUntil: 'load' });
  await page.waitForSelector('body[data-ready="true"]', { timeout: 30_000 });
  await page.waitForSelector('#sec-metrics:not([hidden])', { timeout: 30_000 });
  const reopened = await page.$$eval('#metrics-table tbody tr', rs => rs.length);
  check(reopened === runs.length, `after a reload the job's result is shown again (${reopened} of ${runs.length} metric rows)`);

  check(consoleErrors.length === 0, `no console errors (${consoleErrors.join(' | ')})`);
} catch (e) {
  failed = true;
  console.error(`FAIL: ${e && e.stack ? e.stack : e}`);
  try {
    fs.mkdirSync(path.dirname(shot), { recursive: true });
    await page.screenshot({ path: shot.replace(/\.png$/, '-failure.png'), fullPage: true });
  } catch (_) { /* ignore */ }
} finally {
  await context.close();
  fs.rmSync(userDataDir, { recursive: true, force: true });
  fs.rmSync(downloadsDir, { recursive: true, force: true });
}
process.exit(failed ? 1 : 0);
