// Browser test of the operator page (web/) against a running cabletwin server.
//
//   npm ci --prefix tests/browser
//   CABLETWIN_URL=http://127.0.0.1:8080 node --test tests/browser/
//
// The test does not start the server: the runner starts `cabletwin serve --speed 5`
// and sets CABLETWIN_URL (the base URL, e.g. http://127.0.0.1:8080). Without it the
// tests are skipped. Chromium comes from env CHROMIUM or /usr/bin/chromium.
// Screenshots go to tests/browser/artifacts/ (gitignored).
//
// Stable selectors used (ids in web/index.html; each also has data-testid = id):
//   #conn-status[data-state]            'connecting' | 'open' | 'stalled' | 'closed'
//   #sim-time                           simulated time from the state frames [s]
//   #mode[data-mode]                    holding | moving | fault
//   #goal-x, #goal-y, #goal-z           goal target [m]
//   #goal-frame                         <select> reflector | connection_point
//   #goal-duration                      [s], empty = the planner picks
//   #goal-submit                        send the goal (over the WebSocket)
//   #goal-form[data-last-goal]          id of the last goal the server accepted
//   #goal-error[data-status]            the server's message for a refused goal, HTTP status
//   #goals-body tr[data-goal-id][data-status]   one row per goal, refreshed every second
//   #gain-reflector_integral            gains form field (ids are gain-<path joined by ->)
//   #gains-submit                       apply the edited gains
//   #gains-status[data-status]          HTTP status of the last gains command
//   #gains-error[data-status]           the server's validation message
//   #damping-toggle[aria-checked]       pendulum damping switch (role=switch)
//   #command-log                        aria-live log of command results
//   #payload[data-payload]              name of the held payload ('' when none), in the top bar
//   #view-top, #view-side [data-payloads][data-held]   payload names the view draws, the held one(s)
//   [data-testid="payload-NAME"][data-held]            the payload's row in the state panel
//   #pp-payload, #pp-x, #pp-y, #pp-z    pick & place: payload select, place target [m]
//   #pp-submit, #pp-form[data-last-goal]   send it (grip, release, return to the start); last goal id
//   #goals-body tr .act[data-action]    grip / release marks on a goal's legs
//   #goals-body tr .placement[data-payload]   a placement: "name error"
//   #goal-preview, #pp-preview          preview the form's goal (op `preview`): nothing is sent
//   #preview[data-for][data-state][data-feasible][data-outcome][data-stale]
//                                       the preview card: for 'goal' | 'pp'; 'pending' | 'done' | 'error';
//                                       'true' | 'false'; succeeded | aborted | fault | infeasible
//   #preview-verdict, #preview-reason   "feasible · succeeds" / "infeasible"; the reason (error style)
//   #preview-duration, #preview-track, #preview-swing, #preview-residual, #preview-settle,
//   #preview-final, #preview-forces, #preview-meta   the figures of the card
//   #preview-placements li[data-payload]   predicted placements of a pick & place preview
//   #view-top, #view-side [data-ghost][data-ghost-end]   points of the preview path drawn, its end [mm]
//   #gains-preview                      "Preview change": the standard move with the gains in use and the edited ones
//   #gains-compare[data-state][data-candidate][data-stale]   the comparison ('done' | 'error')
//   #gains-compare-body tr[data-row=KEY] td[data-col="in_use"|"candidate"]   its cells
//   #gains-compare-error                refused candidate gains, naming the field
//   #sensor-T1..T4, #sensor-E1..E3 [data-state]   sensor badges: ok | no_beam | missing | rejected
//   #degraded-item[hidden], #degraded   the top bar's "degraded" badge (shown while the state says degraded)
//   #view-top, #view-side [data-trackers][data-beams]   tracker states the view draws ("ok,no_beam,ok,ok"), the beams ("T1 T3 T4")
//   #fault-fieldset[disabled], #fault-form[data-plant][data-last-fault]   the fault form (usable on plant sim), last id injected
//   #fault-sensor, #fault-index, #fault-kind, #fault-duration, #fault-magnitude, #fault-submit
//                                       sensor, index (0-based; shown T1–T4 / E1–E3), kind, duration [s], magnitude [mm]
//   #fault-preset-t1, #fault-preset-t12 presets: block the beam of T1 (and T2) for 2 s
//   #fault-error[data-status]           the server's message for a refused fault
//   #faults-body tr[data-fault-id][data-active]   one row per injected fault (GET /api/sim/faults), newest first
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const BASE = (process.env.CABLETWIN_URL || '').replace(/\/+$/, '');
const skip = BASE ? false : 'CABLETWIN_URL is not set (start `cabletwin serve` and point it there)';
const HERE = path.dirname(fileURLToPath(import.meta.url));
const ARTIFACTS = path.join(HERE, 'artifacts');
const T = 60_000; // generous: the CI machine is slow
const TEST_TIMEOUT = 180_000;

let browser;
let page;
const pageErrors = [];

async function api(method, p, body) {
  const res = await fetch(BASE + p, {
    method,
    headers: body === undefined ? {} : { 'Content-Type': 'application/json' },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const text = await res.text();
  let json = null;
  try {
    json = text ? JSON.parse(text) : null;
  } catch {
    /* keep null */
  }
  return { status: res.status, body: json, text };
}

/** Polls `fn` until it returns a truthy value; the condition is checked, not slept on. */
async function until(fn, what, timeout = T) {
  const end = Date.now() + timeout;
  let last;
  for (;;) {
    try {
      last = await fn();
      if (last) return last;
    } catch (e) {
      last = e;
    }
    if (Date.now() > end) throw new Error(`timed out after ${timeout} ms waiting for ${what} (last: ${last})`);
    await new Promise((r) => setTimeout(r, 200));
  }
}

async function shot(name) {
  await page.evaluate(() => window.scrollTo(0, 0)); // the top bar is sticky: shoot from the top
  await page.screenshot({ path: path.join(ARTIFACTS, `${name}.png`), fullPage: true });
}

before(async () => {
  if (skip) return;
  fs.mkdirSync(ARTIFACTS, { recursive: true });
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
    args: [
      '--headless',
      '--no-sandbox',
      '--disable-gpu',
      '--disable-quic',
      '--no-first-run',
      '--disable-background-networking',
      '--disable-component-update',
      '--disable-sync',
    ],
  });
  page = await browser.newPage({ viewport: { width: 1366, height: 900 } });
  page.setDefaultTimeout(T);
  page.on('pageerror', (e) => pageErrors.push(e.message));
  await page.goto(BASE + '/');
});

after(async () => {
  if (browser) await browser.close();
});

test('the page connects and the live numbers change', { skip, timeout: TEST_TIMEOUT }, async () => {
  await page.waitForSelector('#conn-status[data-state="open"]');
  await page.waitForFunction(() => /^\d/.test(document.getElementById('sim-time').textContent));
  const t0 = Number(await page.textContent('#sim-time'));
  await page.waitForFunction((t) => Number(document.getElementById('sim-time').textContent) > t, t0);
  const mode = await page.getAttribute('#mode', 'data-mode');
  assert.ok(['holding', 'moving', 'fault'].includes(mode), `mode shown: ${mode}`);
  // the gains form is built from GET /api/gains
  await page.waitForSelector('#gain-reflector_integral');
  // every form control has an accessible name
  const unlabelled = await page.evaluate(() =>
    [...document.querySelectorAll('input, select, textarea, button')]
      .filter((e) => !(e.labels && e.labels.length) && !e.getAttribute('aria-label') && !e.getAttribute('aria-labelledby') && !(e.tagName === 'BUTTON' && e.textContent.trim()))
      .map((e) => e.id || e.outerHTML.slice(0, 60)),
  );
  assert.deepEqual(unlabelled, [], 'controls without a label');
  await shot('01-live-1366');
  assert.deepEqual(pageErrors, [], 'no script errors on the page');
});

test('a reachable goal is sent and reaches succeeded', { skip, timeout: TEST_TIMEOUT }, async () => {
  await page.fill('#goal-x', '0.05');
  await page.fill('#goal-y', '0');
  await page.fill('#goal-z', '0.7');
  await page.selectOption('#goal-frame', 'reflector');
  await page.fill('#goal-duration', '1');
  const before = await page.getAttribute('#goal-form', 'data-last-goal');
  await page.click('#goal-submit');
  await page.waitForFunction((b) => {
    const v = document.getElementById('goal-form').dataset.lastGoal;
    return v !== undefined && v !== b;
  }, before);
  const id = await page.getAttribute('#goal-form', 'data-last-goal');
  assert.ok(id && id !== '?', `the server answered with a goal id (${id})`);
  assert.equal(await page.isHidden('#goal-error'), true, 'no error shown for an accepted goal');
  // wait for a terminal status in the goals table, then check it is the right one
  const row = `#goals-body tr[data-goal-id="${id}"]`;
  await page.waitForSelector(row);
  const handle = await page.waitForFunction(
    (sel) => {
      const tr = document.querySelector(sel);
      const s = tr && tr.dataset.status;
      return ['succeeded', 'canceled', 'aborted'].includes(s) ? s : false;
    },
    row,
    { timeout: 120_000 },
  );
  const status = await handle.jsonValue();
  assert.equal(status, 'succeeded', `goal ${id} ended as ${status}`);
  const rest = await api('GET', `/api/goals/${encodeURIComponent(id)}`);
  assert.equal(rest.status, 200);
  assert.equal(rest.body.status, 'succeeded');
  await shot('02-goal-succeeded');
});

test('the operator sees the audit: the goal the page sent is in it', { skip, timeout: TEST_TIMEOUT }, async () => {
  await page.waitForSelector('#role[data-role="operator"]');
  // the goal of the test before went over the WebSocket: recorded as `WS /api/ws goal`
  await page.waitForFunction(() => [...document.querySelectorAll('#audit-body tr[data-audit-id]')].some((tr) => tr.textContent.includes('/api/ws goal')), null, { timeout: 10000 });
  const audit = await api('GET', '/api/audit?limit=1000');
  assert.equal(audit.status, 200, audit.text);
  assert.ok(audit.body.some((a) => a.method === 'WS' && a.path === '/api/ws goal' && a.status === 201), audit.text);
});

test('a viewer is shown no commands', { skip, timeout: TEST_TIMEOUT }, async () => {
  // the server here has no tokens: a second tab is told it is a viewer, as GET /api/whoami answers one
  const viewer = await browser.newPage({ viewport: { width: 1366, height: 900 } });
  await viewer.route('**/api/whoami', (route) => route.fulfill({ status: 200, contentType: 'application/json', body: JSON.stringify({ role: 'viewer', token_required: true, may_change: false }) }));
  await viewer.goto(BASE + '/');
  await viewer.waitForSelector('body[data-role="viewer"]');
  for (const sel of ['#commands', '#btn-stop', '#gains-submit', '#damping-toggle', '#audit-table']) {
    assert.equal(await viewer.isVisible(sel), false, `${sel} is shown to a viewer`);
  }
  assert.equal((await viewer.textContent('#role')).trim(), 'viewer: read only');
  await viewer.waitForSelector('#conn-status[data-state="open"]');
  assert.equal(await viewer.isVisible('#view-top'), true, 'the views are shown');
  await viewer.close();
});

test('a goal outside the workspace shows the server message', { skip, timeout: TEST_TIMEOUT }, async () => {
  const body = { target: [5, 0, 0.7], frame: 'reflector', duration: 1 };
  await page.fill('#goal-x', '5');
  await page.fill('#goal-y', '0');
  await page.fill('#goal-z', '0.7');
  await page.fill('#goal-duration', '1');
  await page.click('#goal-submit');
  await page.waitForSelector('#goal-error[data-status="422"]:not([hidden])');
  const shown = (await page.textContent('#goal-error')).trim();
  // the same request over REST gives the message the page must show (422 queues nothing)
  const rest = await api('POST', '/api/goals', body);
  assert.equal(rest.status, 422, `REST answer: ${rest.text}`);
  assert.equal(typeof rest.body.message, 'string');
  assert.equal(shown, rest.body.message);
  await page.waitForFunction((m) => document.getElementById('command-log').textContent.includes(m), rest.body.message);
  await shot('03-goal-refused');
});

let originalGains = null;

test('a gain edited in the form is applied', { skip, timeout: TEST_TIMEOUT }, async () => {
  const g0 = await api('GET', '/api/gains');
  assert.equal(g0.status, 200);
  originalGains = g0.body;
  const cur = originalGains.reflector_integral;
  assert.equal(typeof cur, 'number', 'reflector_integral is a number');
  const next = Number((cur > 0 ? cur * 1.25 : 0.05).toPrecision(6));
  await page.fill('#gain-reflector_integral', String(next));
  await page.click('#gains-submit');
  await page.waitForSelector('#gains-status[data-status="200"]');
  assert.equal(await page.isHidden('#gains-error'), true, await page.textContent('#gains-error'));
  const g1 = await api('GET', '/api/gains');
  assert.ok(Math.abs(g1.body.reflector_integral - next) <= 1e-9 * Math.max(1, Math.abs(next)), `server has ${g1.body.reflector_integral}, want ${next}`);
  const shownValue = Number(await page.inputValue('#gain-reflector_integral'));
  assert.ok(Math.abs(shownValue - g1.body.reflector_integral) <= 1e-9 * Math.max(1, Math.abs(next)), `form shows ${shownValue}`);
  await shot('04-gains-applied');
});

test('the controller is switched from the form at rest, and numbers read cleanly', { skip, timeout: TEST_TIMEOUT }, async () => {
  // the choices come from GET /api/health
  const health = await api('GET', '/api/health');
  assert.ok(Array.isArray(health.body.controllers) && health.body.controllers.includes('flat'), JSON.stringify(health.body));
  await page.waitForSelector('#gain-controller option[value="flat"]', { state: 'attached' });
  const options = await page.$$eval('#gain-controller option', (os) => os.map((o) => o.value));
  assert.deepEqual(options, health.body.controllers);
  // an untouched form is not dirty, and no number shows float noise
  assert.equal(await page.isDisabled('#gains-submit'), true, 'nothing edited yet');
  const dither = await page.inputValue('#gain-dither');
  assert.ok(dither.replace(/[-.]/g, '').length <= 12, `dither shown as ${dither}`);
  await until(async () => (await api('GET', '/api/state')).body.mode === 'holding', 'the robot at rest');
  const was = (await api('GET', '/api/gains')).body.controller;
  for (const want of ['flat', was]) {
    await page.selectOption('#gain-controller', want);
    await page.click('#gains-submit');
    await page.waitForFunction((w) => document.getElementById('gain-controller').value === w && document.getElementById('gains-submit').disabled, want);
    await until(async () => (await api('GET', '/api/gains')).body.controller === want, `controller ${want} on the server`);
    assert.equal(await page.isHidden('#gains-error'), true, await page.textContent('#gains-error'));
    await page.waitForFunction((w) => document.getElementById('server-info').textContent.includes(`controller ${w}`), want);
    if (want === 'flat') await shot('05-controller-flat');
  }
  // the online mass estimate is on by default and shown in kg
  await page.waitForFunction(() => / kg /.test(document.getElementById('estimated-mass').textContent));
});

test('the damping switch turns damping off and on', { skip, timeout: TEST_TIMEOUT }, async () => {
  await page.waitForSelector('#damping-toggle:not([disabled])');
  const g0 = await api('GET', '/api/gains');
  const was = g0.body.damping.enabled;
  assert.equal(await page.getAttribute('#damping-toggle', 'aria-checked'), String(was));
  for (const want of [!was, was]) {
    await page.click('#damping-toggle');
    await page.waitForSelector(`#damping-toggle[aria-checked="${want}"]:not([disabled])`);
    await until(async () => (await api('GET', '/api/gains')).body.damping.enabled === want, `damping.enabled = ${want} on the server`);
    if (want !== was) await shot('06-damping-toggled');
  }
});

test('a pick and place sent from the form succeeds and the page shows the payloads', { skip, timeout: TEST_TIMEOUT }, async () => {
  const cfg = (await api('GET', '/api/config')).body;
  const home = [cfg.start[0], cfg.start[1], cfg.start[2] - cfg.l];
  const p0 = await api('GET', '/api/payloads');
  assert.equal(p0.status, 200);
  const names = p0.body.map((p) => p.name);
  assert.ok(names.includes('a'), `the built-in cell has payload a: ${p0.text}`);
  const a0 = p0.body.find((p) => p.name === 'a');
  assert.equal(a0.held, false, 'a rests before the test');
  const place = [-0.175, 0.3031, 0.55];

  // every payload is listed and drawn in both views, none held
  for (const n of names) await page.waitForSelector(`[data-testid="payload-${n}"][data-held="false"]`, { state: 'attached' });
  for (const v of ['#view-top', '#view-side']) {
    await page.waitForFunction(([sel, want]) => (document.querySelector(sel).dataset.payloads || '').split(' ').sort().join(' ') === want, [v, [...names].sort().join(' ')]);
    assert.equal(await page.getAttribute(v, 'data-held'), '');
  }
  assert.equal(await page.textContent('#payload'), 'none');
  await until(async () => (await api('GET', '/api/state')).body.mode === 'holding', 'the robot at rest');

  // watch the held payload in the top bar and the views (held for about a second of wall time)
  await page.evaluate(() => {
    window.__held = new Set();
    const note = () => {
      const p = document.getElementById('payload').dataset.payload;
      if (p) window.__held.add(`bar:${p}`);
      for (const v of ['view-top', 'view-side']) {
        const h = document.getElementById(v).dataset.held;
        if (h) window.__held.add(`${v}:${h}`);
      }
    };
    window.__heldObserver = new MutationObserver(note);
    for (const id of ['payload', 'view-top', 'view-side']) window.__heldObserver.observe(document.getElementById(id), { attributes: true });
  });

  await page.selectOption('#pp-payload', 'a');
  await page.fill('#pp-x', String(place[0]));
  await page.fill('#pp-y', String(place[1]));
  await page.fill('#pp-z', String(place[2]));
  const before = await page.getAttribute('#pp-form', 'data-last-goal');
  await page.click('#pp-submit');
  await page.waitForFunction((b) => {
    const v = document.getElementById('pp-form').dataset.lastGoal;
    return v !== undefined && v !== b;
  }, before);
  const id = await page.getAttribute('#pp-form', 'data-last-goal');
  assert.ok(id && id !== '?', `the server answered with a goal id (${id})`);
  assert.equal(await page.isHidden('#pp-error'), true, await page.textContent('#pp-error'));

  // the goal the form sent: grip where a rests, release at the place target, back to the start
  const sent = (await api('GET', `/api/goals/${id}`)).body;
  assert.deepEqual(
    sent.waypoints.map((w) => w.action || null),
    ['grip', 'release', null],
    JSON.stringify(sent.waypoints),
  );
  const close = (u, v, tol) => u.every((x, i) => Math.abs(x - v[i]) <= tol);
  assert.ok(close(sent.waypoints[0].target, a0.position, 1e-9), `grip at ${sent.waypoints[0].target}`);
  assert.ok(close(sent.waypoints[1].target, place, 1e-9), `release at ${sent.waypoints[1].target}`);
  assert.ok(close(sent.waypoints[2].target, home, 1e-9), `return to ${sent.waypoints[2].target}`);

  const row = `#goals-body tr[data-goal-id="${id}"]`;
  await page.waitForSelector(`${row} .act[data-action="grip"]`);
  await page.waitForSelector(`${row} .act[data-action="release"]`);
  const handle = await page.waitForFunction(
    (sel) => {
      const s = document.querySelector(sel)?.dataset.status;
      return ['succeeded', 'canceled', 'aborted'].includes(s) ? s : false;
    },
    row,
    { timeout: 60_000 },
  );
  const done = (await api('GET', `/api/goals/${id}`)).body;
  assert.equal(await handle.jsonValue(), 'succeeded', `goal ${id}: ${done.status} ${done.reason}`);

  // the placement: in the goals table as "a <error>", the error the server reports
  assert.equal(done.placements.length, 1, JSON.stringify(done.placements));
  assert.equal(done.placements[0].name, 'a');
  const cell = await page.waitForSelector(`${row} .placement[data-payload="a"]`);
  const text = (await cell.textContent()).trim();
  const m = /^a ([0-9.]+) µm$/.exec(text);
  assert.ok(m, `placement shown as "${text}"`);
  assert.ok(Math.abs(Number(m[1]) - done.placements[0].error * 1e6) <= 0.051, `${text} vs ${done.placements[0].error} m`);

  // it was shown held while carried, and rests at the place now
  const held = await page.evaluate(() => {
    window.__heldObserver.disconnect();
    return [...window.__held].sort();
  });
  assert.deepEqual(held, ['bar:a', 'view-side:a', 'view-top:a'], 'a shown held in the top bar and both views');
  await page.waitForFunction(() => document.getElementById('payload').textContent === 'none');
  await page.waitForSelector('[data-testid="payload-a"][data-held="false"]');
  await page.waitForFunction(
    (want) => {
      const tr = document.querySelector('[data-testid="payload-a"]');
      return [2, 3, 4].every((c, i) => Math.abs(Number(tr.cells[c].textContent) - want[i] * 1000) < 1);
    },
    place,
  );
  assert.equal(await page.getAttribute('#view-top', 'data-held'), '');
  assert.match(await page.getAttribute('#view-top', 'data-payloads'), /(^| )a( |$)/);
  await shot('08-pick-and-place');

  // put a back where it was, over REST, so the test can run again on this server
  const now = (await api('GET', '/api/payloads')).body.find((p) => p.name === 'a');
  const back = await api('POST', '/api/goals', {
    waypoints: [
      { target: now.position, action: 'grip' },
      { target: a0.position, action: 'release' },
      { target: home },
    ],
  });
  assert.equal(back.status, 201, back.text);
  let g = back.body;
  while (!['succeeded', 'canceled', 'aborted'].includes(g.status)) g = (await api('GET', `/api/goals/${g.id}?wait=30`)).body;
  assert.equal(g.status, 'succeeded', `putting a back: ${g.reason}`);
  assert.deepEqual(pageErrors, [], 'no script errors on the page');
});

async function goalCount() {
  const r = await api('GET', '/api/goals');
  assert.equal(r.status, 200);
  return (Array.isArray(r.body) ? r.body : r.body.goals).length;
}

/** Waits for `seconds` of simulated time to pass (a goal sent by mistake would have started by then). */
async function simWait(seconds) {
  const t0 = (await api('GET', '/api/state')).body.time;
  await until(async () => (await api('GET', '/api/state')).body.time > t0 + seconds, `${seconds} s of simulated time`);
}

const NUM = (text, unit) => {
  const m = new RegExp(`^(-?[0-9.]+) ${unit}`).exec(text.trim());
  assert.ok(m, `"${text}" is a number in ${unit}`);
  return Number(m[1]);
};

test('a goal previewed from the goal form shows its figures and ghost path, and nothing is sent', { skip, timeout: TEST_TIMEOUT }, async () => {
  await until(async () => (await api('GET', '/api/state')).body.mode === 'holding', 'the robot at rest');
  const n0 = await goalCount();
  const s0 = (await api('GET', '/api/state')).body;
  assert.equal(s0.active_goal, null);
  const target = [s0.reference[0] + 0.15, s0.reference[1] + 0.1, s0.reference[2]];
  await page.fill('#goal-x', String(target[0]));
  await page.fill('#goal-y', String(target[1]));
  await page.fill('#goal-z', String(target[2]));
  await page.selectOption('#goal-frame', 'reflector');
  await page.fill('#goal-duration', '');
  await page.click('#goal-preview');
  await page.waitForSelector('#preview[data-for="goal"][data-state="done"]:not([hidden])');
  assert.equal(await page.getAttribute('#preview', 'data-feasible'), 'true');
  assert.equal(await page.getAttribute('#preview', 'data-outcome'), 'succeeded');
  assert.match(await page.textContent('#preview-verdict'), /^feasible/);
  assert.equal(await page.isHidden('#preview-reason'), true, await page.textContent('#preview-reason'));

  // the figures agree with the same preview over REST (the copy's noise seed is fixed; only the start differs, by noise)
  const rest = await api('POST', '/api/goals/preview', { target, frame: 'reflector' });
  assert.equal(rest.status, 200, rest.text);
  assert.equal(rest.body.feasible, true, rest.text);
  const track = NUM(await page.textContent('#preview-track'), 'mm');
  const want = rest.body.max_tracking_error_m * 1e3;
  assert.ok(track > 0 && Math.abs(track - want) <= 0.15 * want + 0.02, `tracking error shown ${track} mm, REST ${want} mm`);
  assert.equal(NUM(await page.textContent('#preview-duration'), 's'), Number(rest.body.planned_duration.toFixed(2)));
  const swing = NUM(await page.textContent('#preview-swing'), 'mrad');
  assert.ok(Math.abs(swing - rest.body.max_swing_rad * 1e3) <= 0.15 * rest.body.max_swing_rad * 1e3 + 0.05, `swing ${swing} mrad`);
  assert.match(await page.textContent('#preview-forces'), /^[0-9.]+–[0-9.]+ N/);
  assert.match(await page.textContent('#preview-meta'), /computed in [0-9.]+ ms/);

  // the predicted path is drawn in both views, ending at the target
  for (const v of ['#view-top', '#view-side']) {
    const pts = Number(await page.getAttribute(v, 'data-ghost'));
    assert.ok(pts > 10, `${v} draws a preview path of ${pts} points`);
    const end = (await page.getAttribute(v, 'data-ghost-end')).split(',').map(Number);
    assert.ok(end.every((x, i) => Math.abs(x - target[i] * 1e3) < 1), `${v}: the path ends at ${end} mm, target ${target}`);
  }

  // nothing was queued, and the robot did not move
  await simWait(2);
  assert.equal(await goalCount(), n0, 'no goal created by the preview');
  const s1 = (await api('GET', '/api/state')).body;
  assert.equal(s1.active_goal, null);
  assert.equal(s1.mode, 'holding');
  assert.deepEqual(s1.reference, s0.reference, 'the reference stayed');
  assert.ok(Math.hypot(...s1.reflector.map((x, i) => x - s0.reflector[i])) < 2e-4, `the reflector stayed: ${s0.reflector} -> ${s1.reflector}`);
  await shot('09-preview-goal');
  await page.locator('.views').screenshot({ path: path.join(ARTIFACTS, '09-preview-views.png') });

  // the form changes: the ghost goes and the card says it is outdated
  await page.fill('#goal-x', String(target[0] - 0.05));
  await page.waitForSelector('#preview[data-stale="true"] #preview-stale:not([hidden])');
  for (const v of ['#view-top', '#view-side']) assert.equal(await page.getAttribute(v, 'data-ghost'), '0');
  assert.deepEqual(pageErrors, [], 'no script errors on the page');
});

test('an infeasible target previews with its reason, no ghost path, and nothing queued', { skip, timeout: TEST_TIMEOUT }, async () => {
  const n0 = await goalCount();
  const body = { target: [2, 0, 0.7], frame: 'reflector' };
  await page.fill('#goal-x', '2');
  await page.fill('#goal-y', '0');
  await page.fill('#goal-z', '0.7');
  await page.fill('#goal-duration', '');
  await page.click('#goal-preview');
  await page.waitForSelector('#preview[data-state="done"][data-feasible="false"]');
  assert.equal(await page.getAttribute('#preview', 'data-outcome'), 'infeasible');
  assert.equal((await page.textContent('#preview-verdict')).trim(), 'infeasible');
  const rest = await api('POST', '/api/goals/preview', body);
  assert.equal(rest.status, 200, rest.text);
  assert.equal(rest.body.feasible, false);
  assert.ok(rest.body.reason, rest.text);
  assert.equal(await page.isVisible('#preview-reason'), true, 'the reason is shown');
  assert.equal((await page.textContent('#preview-reason')).trim(), `Infeasible: ${rest.body.reason}`);
  assert.equal(await page.$eval('#preview-reason', (e) => e.classList.contains('error')), true, 'in the error style');
  assert.equal(await page.isHidden('#preview-figures'), true, 'no figures for an infeasible goal');
  assert.equal(await page.isHidden('#preview-plots'), true, 'no plots for an infeasible goal');
  for (const v of ['#view-top', '#view-side']) assert.equal(await page.getAttribute(v, 'data-ghost'), '0', `${v}: no ghost path`);
  assert.equal(await page.isHidden('#goal-error'), true, 'the goal form shows no refusal: nothing was sent');
  await simWait(1);
  assert.equal(await goalCount(), n0, 'nothing queued');
  assert.equal((await api('GET', '/api/state')).body.active_goal, null);
  await shot('10-preview-infeasible');
});

test('a pick and place previewed from its form lists the predicted placement and moves nothing', { skip, timeout: TEST_TIMEOUT }, async () => {
  const n0 = await goalCount();
  const a0 = (await api('GET', '/api/payloads')).body.find((p) => p.name === 'a');
  assert.equal(a0.held, false);
  const place = [-0.175, 0.3031, 0.55];
  await page.selectOption('#pp-payload', 'a');
  await page.fill('#pp-x', String(place[0]));
  await page.fill('#pp-y', String(place[1]));
  await page.fill('#pp-z', String(place[2]));
  await page.click('#pp-preview');
  await page.waitForSelector('#preview[data-for="pp"][data-state="done"]');
  assert.equal(await page.getAttribute('#preview', 'data-feasible'), 'true', await page.textContent('#preview'));
  assert.equal(await page.getAttribute('#preview', 'data-outcome'), 'succeeded', await page.textContent('#preview'));
  // the card sits under the pick & place form now
  assert.equal(await page.$eval('#preview', (e) => e.previousElementSibling.id), 'pp-form');
  const li = await page.waitForSelector('#preview-placements li[data-payload="a"]');
  const text = (await li.textContent()).trim();
  const m = /^a set down ([0-9.]+) µm from its target/.exec(text);
  assert.ok(m, `placement shown as "${text}"`);
  assert.ok(Number(m[1]) < 1000, text);
  assert.ok(Number(await page.getAttribute('#view-top', 'data-ghost')) > 10, 'the pick and place path is drawn');
  await simWait(1);
  assert.equal(await goalCount(), n0, 'nothing queued');
  const a1 = (await api('GET', '/api/payloads')).body.find((p) => p.name === 'a');
  assert.equal(a1.held, false);
  assert.deepEqual(a1.position, a0.position, 'a rests where it was');
  await shot('11-preview-pick-and-place');
  await page.locator('.views').screenshot({ path: path.join(ARTIFACTS, '11-preview-pick-and-place-views.png') });
  await page.click('#preview-clear');
  assert.equal(await page.isHidden('#preview'), true);
  assert.equal(await page.getAttribute('#view-top', 'data-ghost'), '0');
});

test('the gains preview compares the gains in use with the candidate and applies nothing', { skip, timeout: TEST_TIMEOUT }, async () => {
  await until(async () => (await api('GET', '/api/state')).body.mode === 'holding', 'the robot at rest');
  const g0 = (await api('GET', '/api/gains')).body;
  const ref = (await api('GET', '/api/state')).body.reference;
  const r = [0.02, 0.02, 0.02];
  assert.notDeepEqual(g0.damping.r, r, 'the candidate differs from the gains in use');
  for (let i = 0; i < 3; i++) await page.fill(`#gain-damping-r-${i}`, String(r[i]));
  await page.click('#gains-preview');
  await page.waitForSelector('#gains-compare[data-state="done"]:not([hidden])');
  assert.equal(await page.getAttribute('#gains-compare', 'data-candidate'), 'succeeded');

  // the standard move: 0.2 m along x from the reference, the planner's shortest duration
  const dx = ref[0] + 0.2 > 0.3 ? -0.2 : 0.2;
  const move = { target: [ref[0] + dx, ref[1], ref[2]], frame: 'reflector' };
  assert.match(await page.textContent('#gains-compare-move'), new RegExp(`→ \\[${move.target[0].toFixed(3)}, ${move.target[1].toFixed(3)}, ${move.target[2].toFixed(3)}\\] m`));
  const [inUse, cand] = await Promise.all([api('POST', '/api/goals/preview', move), api('POST', '/api/goals/preview', { ...move, gains: { damping: { r } } })]);
  assert.equal(inUse.status, 200, inUse.text);
  assert.equal(cand.status, 200, cand.text);
  const cell = (row, col) => page.textContent(`#gains-compare-body tr[data-row="${row}"] td[data-col="${col}"]`);
  for (const [col, ans] of [
    ['in_use', inUse.body],
    ['candidate', cand.body],
  ]) {
    const track = NUM(await cell('track', col), 'mm');
    const want = ans.max_tracking_error_m * 1e3;
    assert.ok(Math.abs(track - want) <= 0.15 * want + 0.02, `${col}: tracking error ${track} mm, REST ${want} mm`);
    NUM(await cell('swing', col), 'mrad');
    NUM(await cell('residual', col), 'mrad');
    assert.match(await cell('settle', col), /^([0-9.]+ s|does not settle)/);
    const f = /^([0-9.]+)–([0-9.]+) N/.exec((await cell('forces', col)).trim());
    assert.ok(f, `${col}: force envelope ${await cell('forces', col)}`);
    assert.ok(Math.abs(Number(f[2]) - ans.max_cable_force_n) < 0.5, `${col}: max force ${f[2]} N, REST ${ans.max_cable_force_n} N`);
  }
  // nothing applied: the server's gains are as they were, the edits still pending in the form
  assert.deepEqual((await api('GET', '/api/gains')).body, g0, 'GET /api/gains unchanged');
  assert.equal(await page.isEnabled('#gains-submit'), true, 'the edit is still to apply');
  assert.equal(await page.inputValue('#gain-damping-r-0'), '0.02');
  await page.locator('section.gains').scrollIntoViewIfNeeded();
  await page.locator('section.gains').screenshot({ path: path.join(ARTIFACTS, '12-gains-preview.png') });

  // refused candidate gains: an error naming the field, the gains in use still compared
  await page.fill('#gain-position-poles-0', '1');
  await page.waitForSelector('#gains-compare[data-stale="true"]');
  await page.click('#gains-preview');
  await page.waitForSelector('#gains-compare[data-state="error"][data-candidate="refused"]');
  const err = await page.textContent('#gains-compare-error');
  assert.equal(await page.isVisible('#gains-compare-error'), true);
  assert.match(err, /field position\.poles\[0\]/, err);
  assert.equal((await cell('outcome', 'candidate')).trim(), 'refused');
  NUM(await cell('track', 'in_use'), 'mm');
  assert.deepEqual((await api('GET', '/api/gains')).body, g0, 'GET /api/gains unchanged');

  await page.click('#gains-revert');
  await page.waitForSelector('#gains-submit:disabled');
  assert.equal(await page.getAttribute('#gains-compare', 'data-stale'), 'true', 'reverted: the comparison is outdated');
  assert.deepEqual((await api('GET', '/api/gains')).body, g0);
  assert.deepEqual(pageErrors, [], 'no script errors on the page');
});

/** Waits until no fault is active and every sensor is ok again (the next test starts clean). */
async function sensorsClear() {
  await until(async () => {
    const [f, s] = await Promise.all([api('GET', '/api/sim/faults'), api('GET', '/api/state')]);
    return f.body.every((x) => !x.active) && s.body.sensors.degraded === false && s.body.mode === 'holding';
  }, 'no fault active and all sensors ok');
}

test('a beam loss injected from the fault form shows T2 without beam and degraded, then both clear', { skip, timeout: TEST_TIMEOUT }, async () => {
  const health = await api('GET', '/api/health');
  assert.equal(health.body.plant, 'sim', 'the test server runs the simulated plant');
  await page.waitForSelector('#fault-fieldset:not([disabled])');
  assert.equal(await page.getAttribute('#fault-form', 'data-plant'), 'sim');
  await sensorsClear();
  for (const n of ['T1', 'T2', 'T3', 'T4', 'E1', 'E2', 'E3']) await page.waitForSelector(`#sensor-${n}[data-state="ok"]`);
  assert.equal(await page.isHidden('#degraded-item'), true, 'not degraded before the fault');
  const n0 = (await api('GET', '/api/sim/faults')).body.length;

  // 20 simulated seconds (4 s of wall time at --speed 5): long enough to see it, and to shoot it
  const duration = 20;
  await page.selectOption('#fault-sensor', 'tracker');
  await page.selectOption('#fault-index', '1');
  assert.equal((await page.textContent('#fault-index option:checked')).trim(), 'T2', 'index 1 is shown as T2');
  await page.selectOption('#fault-kind', 'beam_loss');
  assert.equal(await page.isDisabled('#fault-magnitude'), true, 'no magnitude for a beam loss');
  await page.fill('#fault-duration', String(duration));
  const last = await page.getAttribute('#fault-form', 'data-last-fault');
  await page.click('#fault-submit');
  await page.waitForFunction((b) => {
    const v = document.getElementById('fault-form').dataset.lastFault;
    return v !== undefined && v !== b;
  }, last);
  const id = Number(await page.getAttribute('#fault-form', 'data-last-fault'));
  assert.equal(await page.isHidden('#fault-error'), true, await page.textContent('#fault-error'));

  // the server has it as the form said: tracker index 1, beam loss, 20 s
  const list = (await api('GET', '/api/sim/faults')).body;
  assert.equal(list.length, n0 + 1, 'one fault injected');
  const f = list.find((x) => x.id === id);
  assert.ok(f, `fault ${id} listed: ${JSON.stringify(list)}`);
  assert.deepEqual([f.sensor, f.index, f.kind, f.duration], ['tracker', 1, 'beam_loss', duration]);
  assert.ok(Math.abs(f.end - f.start - duration) < 1e-6, `it acts from ${f.start} to ${f.end}`);

  // T2 without beam, the others ok, degraded in the top bar; the views draw T2 without its beam
  const t2 = await page.waitForSelector('#sensor-T2[data-state="no_beam"]');
  assert.match(await t2.textContent(), /no beam/);
  for (const n of ['T1', 'T3', 'T4', 'E1', 'E2', 'E3']) assert.equal(await page.getAttribute(`#sensor-${n}`, 'data-state'), 'ok', `${n} ok`);
  await page.waitForSelector('#degraded-item:not([hidden])');
  assert.match(await page.textContent('#degraded'), /degraded: T2$/);
  assert.match(await page.textContent('#sensors-note'), /3 of 4 trackers and 3 of 3 encoders in use/);
  for (const v of ['#view-top', '#view-side']) {
    await page.waitForFunction((sel) => document.querySelector(sel).dataset.trackers === 'ok,no_beam,ok,ok', v);
    assert.equal(await page.getAttribute(v, 'data-beams'), 'T1 T3 T4', `${v}: no beam from T2`);
  }
  // the faults table lists it as active
  const row = `#faults-body tr[data-fault-id="${id}"]`;
  await page.waitForSelector(`${row}[data-active="true"]`);
  assert.equal((await page.textContent(`${row} td:nth-child(2)`)).trim(), 'T2');
  assert.match(await page.textContent(`${row} td:nth-child(3)`), /^beam loss, 20 s$/);
  await shot('13-fault-active');
  await page.locator('.views').screenshot({ path: path.join(ARTIFACTS, '13-fault-active-views.png') });

  // the fault ends: T2 ok again, degraded gone, not before the fault's end in simulated time
  const handle = await page.waitForFunction(() => {
    const ok = document.getElementById('sensor-T2').dataset.state === 'ok' && document.getElementById('degraded-item').hidden;
    return ok ? Number(document.getElementById('sim-time').textContent) : false;
  });
  const tClear = await handle.jsonValue();
  assert.ok(tClear >= f.end - 0.05, `cleared at t = ${tClear} s, the fault ends at ${f.end} s`);
  for (const v of ['#view-top', '#view-side']) await page.waitForFunction((sel) => document.querySelector(sel).dataset.beams === 'T1 T2 T3 T4', v);
  await page.waitForSelector(`${row}[data-active="false"]`);
  assert.equal((await page.textContent(`${row} .badge`)).trim(), 'ended');
  assert.equal((await api('GET', '/api/sim/faults')).body.find((x) => x.id === id).active, false);
  assert.deepEqual(pageErrors, [], 'no script errors on the page');
});

test('an invalid fault shows the server message naming the field, and nothing is injected', { skip, timeout: TEST_TIMEOUT }, async () => {
  await sensorsClear();
  const n0 = (await api('GET', '/api/sim/faults')).body.length;
  const rows0 = await page.$$eval('#faults-body tr[data-fault-id]', (trs) => trs.length);
  const last = await page.getAttribute('#fault-form', 'data-last-fault');
  await page.selectOption('#fault-sensor', 'tracker');
  await page.selectOption('#fault-index', '1');
  await page.selectOption('#fault-kind', 'outlier');
  assert.equal(await page.isEnabled('#fault-magnitude'), true, 'an outlier takes a magnitude');
  await page.fill('#fault-duration', '1');
  await page.fill('#fault-magnitude', '5000'); // 5 m: beyond the ±1 m the server takes
  await page.click('#fault-submit');
  await page.waitForSelector('#fault-error[data-status="422"]:not([hidden])');
  const shown = (await page.textContent('#fault-error')).trim();
  // the same body over REST (the form sends mm as metres): refused with the message the page shows
  const rest = await api('POST', '/api/sim/faults', { sensor: 'tracker', index: 1, kind: 'outlier', duration: 1, magnitude: 5 });
  assert.equal(rest.status, 422, rest.text);
  assert.equal(rest.body.error, 'invalid_fault');
  assert.equal(shown, rest.body.message);
  assert.match(shown, /`magnitude`/, `the message names the field: ${shown}`);
  await page.waitForFunction((m) => document.getElementById('command-log').textContent.includes(m), rest.body.message);
  await simWait(1);
  assert.equal((await api('GET', '/api/sim/faults')).body.length, n0, 'GET /api/sim/faults lists nothing new');
  assert.equal(await page.$$eval('#faults-body tr[data-fault-id]', (trs) => trs.length), rows0, 'no row added');
  assert.equal(await page.getAttribute('#fault-form', 'data-last-fault'), last);
  assert.equal((await api('GET', '/api/state')).body.sensors.degraded, false);
  await page.locator('#fault-form').scrollIntoViewIfNeeded();
  await page.locator('#fault-form').screenshot({ path: path.join(ARTIFACTS, '14-fault-refused.png') });
  // editing the form clears the message
  await page.fill('#fault-magnitude', '10');
  assert.equal(await page.isHidden('#fault-error'), true);
});

test('an outlier shows its tracker rejected, and the preset blocks the beam of T1', { skip, timeout: TEST_TIMEOUT }, async () => {
  await sensorsClear();
  const n0 = (await api('GET', '/api/sim/faults')).body.length;
  // every state the T1 badge takes (the preset's 2 simulated s are 0.4 s of wall time at --speed 5)
  await page.evaluate(() => {
    const el = document.getElementById('sensor-T1');
    window.__t1 = new Set([el.dataset.state]);
    window.__t1Observer = new MutationObserver(() => window.__t1.add(el.dataset.state));
    window.__t1Observer.observe(el, { attributes: true, attributeFilter: ['data-state'] });
  });
  await page.selectOption('#fault-sensor', 'tracker');
  await page.selectOption('#fault-index', '2');
  await page.selectOption('#fault-kind', 'outlier');
  await page.fill('#fault-duration', '30');
  await page.fill('#fault-magnitude', '10');
  await page.click('#fault-submit');
  await page.waitForSelector('#sensor-T3[data-state="rejected"]');
  assert.match(await page.textContent('#sensor-T3'), /rejected/);
  // the views draw T3 in the warning style, its beam still drawn (dashed) while it is rejected
  await page.waitForFunction(() => document.getElementById('view-top').dataset.trackers === 'ok,ok,rejected,ok');
  assert.equal(await page.getAttribute('#view-top', 'data-beams'), 'T1 T2 T3 T4');
  await page.locator('.views').screenshot({ path: path.join(ARTIFACTS, '15-fault-rejected-views.png') });

  await page.click('#fault-preset-t1');
  await until(async () => (await api('GET', '/api/sim/faults')).body.length === n0 + 2, 'two faults listed');
  const list = (await api('GET', '/api/sim/faults')).body.slice(-2);
  assert.deepEqual(
    list.map((f) => [f.sensor, f.index, f.kind, f.duration, f.magnitude]),
    [
      ['tracker', 2, 'outlier', 30, 0.01],
      ['tracker', 0, 'beam_loss', 2, 0],
    ],
    'magnitude sent in metres; the preset as labelled',
  );
  await page.waitForSelector(`#faults-body tr[data-fault-id="${list[1].id}"]`);
  await until(async () => !(await api('GET', '/api/sim/faults')).body.find((f) => f.id === list[1].id).active, 'the preset fault over');
  await page.waitForSelector('#sensor-T1[data-state="ok"]');
  const seen = await page.evaluate(() => {
    window.__t1Observer.disconnect();
    return [...window.__t1].sort();
  });
  // (its first readings back may be refused, 'rejected', while the estimate catches up)
  assert.ok(seen.includes('no_beam'), `T1 was shown without beam: ${seen}`);
  assert.ok(seen.every((x) => ['ok', 'no_beam', 'rejected'].includes(x)), `T1 states: ${seen}`);
  await sensorsClear();
  await page.waitForSelector('#degraded-item[hidden]', { state: 'attached' });
  await page.waitForSelector(`#faults-body tr[data-fault-id="${list[0].id}"][data-active="false"]`);
  assert.deepEqual(pageErrors, [], 'no script errors on the page');
});

test('a calibration started from the panel shows its progress and the before/after table, and is applied', { skip, timeout: TEST_TIMEOUT }, async () => {
  await page.setViewportSize({ width: 1366, height: 900 });
  await page.waitForSelector('#mode[data-mode="holding"]', { timeout: 30000 });
  // the fidelity line reads the state's model_residual
  await page.waitForFunction(() => /consistent|judged/.test(document.getElementById('fidelity').textContent));
  // the on-line line reads GET /api/calibration/online
  await page.waitForFunction(() => /On-line estimate: (the model fits|the model no longer fits|a correction is proposed); \d+ rest readings/.test(document.getElementById('cal-online').textContent));
  const flags = await page.$eval('#cal-online', (el) => [el.dataset.flagged, el.dataset.proposal]);
  assert.ok(flags.every((f) => f === 'true' || f === 'false'), `flagged and proposal shown: ${flags}`);
  await page.fill('#cal-poses', '6');
  for (const v of ['cable_offsets', 'l', 'masses']) await page.uncheck(`input[name="cal-param"][value="${v}"]`);
  await page.click('#btn-calibrate');
  await page.waitForSelector('#calibration[data-status="running"]');
  await page.waitForFunction(() => /pose \d+ of 6/.test(document.getElementById('cal-status').textContent));
  assert.equal(await page.isVisible('#btn-cal-cancel'), true, 'a running calibration can be canceled');
  // a goal meanwhile is refused: the calibration has the robot
  const refused = await api('POST', '/api/goals', { target: [0.0, 0.0, 0.7] });
  assert.equal(refused.status, 409, refused.text);
  assert.equal(refused.body.error, 'calibrating', refused.text);
  await page.waitForSelector('#calibration[data-status="succeeded"]', { timeout: 120000 });
  await page.waitForSelector('#cal-body tr[data-param="pulleys[0][2]"]');
  const rows = await page.$$eval('#cal-body tr', (trs) => trs.map((tr) => [...tr.children].map((td) => td.textContent)));
  assert.equal(rows.length, 9, `the nine pulley coordinates: ${JSON.stringify(rows)}`);
  assert.ok(rows.every((r) => / mm$/.test(r[4])), `each with its sigma: ${JSON.stringify(rows)}`);
  assert.match(await page.textContent('#cal-summary'), /residuals before: cables .* after: cables/);
  await shot('08-calibration');
  await page.click('#btn-cal-apply');
  await page.waitForFunction(() => /is applied/.test(document.getElementById('cal-status').textContent));
  const list = await api('GET', '/api/calibration');
  const last = list.body[list.body.length - 1];
  assert.equal(last.status, 'succeeded', list.text);
  assert.ok(Number.isFinite(last.applied), list.text);
  const cfg = await api('GET', '/api/config');
  const p = last.result.parameters.find((q) => q.name === 'pulleys[0][2]');
  assert.equal(cfg.body.pulleys[0][2], p.identified, 'the model in use is the identified one');
  await page.waitForSelector('#model-banner[hidden]', { state: 'attached' });
  assert.deepEqual(pageErrors, [], 'no script errors on the page');
});

test('the layout fits laptop and tablet widths', { skip, timeout: TEST_TIMEOUT }, async () => {
  for (const [w, h] of [
    [1366, 768],
    [768, 1024],
  ]) {
    await page.setViewportSize({ width: w, height: h });
    await page.waitForFunction((width) => window.innerWidth === width, w);
    const sw = await page.evaluate(() => document.scrollingElement.scrollWidth);
    assert.ok(sw <= w, `no horizontal scrolling at ${w} px (scrollWidth ${sw})`);
    await shot(`07-layout-${w}`);
  }
  assert.deepEqual(pageErrors, [], 'no script errors on the page');
});

after(async () => {
  if (skip || !originalGains) return;
  // leave the server's gains as they were
  await api('PATCH', '/api/gains', { reflector_integral: originalGains.reflector_integral });
});
