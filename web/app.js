// cabletwin operator page: wires the live link, the views, the plots and the forms.
import { Link, rest, errorMessage, getToken, setToken } from './link.js';
import { refreshRole } from './audit.js';
import { initCalibration, showFidelity } from './calibration.js';
import { mm, smallLength, mrad, fixed, norm, vecM, num } from './format.js';
import { createLog } from './log.js';
import { initFaults } from './faults.js';
import { initGains } from './gainspanel.js';
import { initLive } from './live.js';
import { initPreview } from './preview.js';
import { $, setCell, setText, showFormError, readNumber, formBody, syncRows } from './dom.js';
import { sensorHealth, sensorName, sensorBadgeText, stateWords, degradedNote, degradedBadgeText, TRACKERS, ENCODERS } from './sensors.js';

let config = null;
let latest = null;
let frameDirty = false;
let goals = [];
let payloads = []; // GET /api/payloads: [{name, mass, position, held}]
let lastHeld; // the state's `payload` last seen (undefined before the first frame)
let lastSaturation = null; // {t: sim time, wall: ms}
const log = createLog(() => latest);

// ---------- views and plots ----------
const live = initLive();
const views = live.views;

function onState(s) {
  if (!s || typeof s !== 'object' || num(s.time) === null) return;
  latest = s;
  frameDirty = true;
  live.onState(s);
  if (s.saturated === true) lastSaturation = { t: s.time, wall: performance.now() };
  // a grip or a release: the polled list is stale at once
  const held = typeof s.payload === 'string' ? s.payload : null;
  if (held !== lastHeld) {
    lastHeld = held;
    refreshPayloads();
  }
  faults.onState(s);
}

function renderState() {
  const s = latest;
  if (!s) return;
  setText('sim-time', fixed(s.time, 3));
  const mode = typeof s.mode === 'string' ? s.mode : '—';
  renderMode();
  const held = typeof s.payload === 'string' && s.payload ? s.payload : '';
  setText('payload', held || 'none');
  $('payload').dataset.payload = held;
  const fault = mode === 'fault';
  $('fault-banner').hidden = !fault;
  setText('fault-reason', fault ? s.fault_reason || 'no reason given' : '');
  $('btn-recover').classList.toggle('primary', fault);

  // saturation: lit now, or recently (a tick-level flag is easy to miss at 30 frames/s)
  const sat = $('saturation');
  const recent = lastSaturation && performance.now() - lastSaturation.wall < 5000;
  sat.dataset.saturated = s.saturated === true ? 'true' : recent ? 'recent' : 'false';
  setText('saturation-text', s.saturated === true ? 'SATURATED' : recent ? `saturated at t = ${lastSaturation.t.toFixed(2)} s` : 'no saturation');

  setText('deadline-misses', s.deadline_misses == null ? '—' : String(s.deadline_misses));
  const m = s.estimated_mass;
  setText('estimated-mass', m ? `${fixed(m.end_effector_kg, 3)} kg (${fixed(m.reflector_kg, 3)})` : 'off');
  const e = Array.isArray(s.tracking_error) ? s.tracking_error : null;
  setText('err-norm', smallLength(norm(e)));
  for (let i = 0; i < 3; i++) {
    setText(`r-refl-${i}`, mm(s.reflector?.[i]));
    setText(`r-ref-${i}`, mm(s.reference?.[i]));
    setText(`r-err-${i}`, mm(e?.[i]));
    setText(`r-cp-${i}`, mm(s.connection_point?.[i]));
    setText(`r-f-${i}`, fixed(s.cable_forces?.[i], 2));
    setText(`r-len-${i}`, mm(s.cable_lengths?.[i], 2));
  }
  const p = s.pendulum || {};
  setText('r-theta', mrad(p.theta));
  setText('r-phi', mrad(p.phi));
  renderActiveGoal();
  renderPayloadRows();
  renderSensors(s.sensors);
  showFidelity(s);
  live.render(s);
}

/** The sensor badges in the state card, the degraded badge in the top bar and the card's note. */
function renderSensors(sensors) {
  const h = sensorHealth(sensors);
  for (let i = 0; i < TRACKERS; i++) setSensorBadge(sensorName('tracker', i), h ? h.trackers[i] : '');
  for (let i = 0; i < ENCODERS; i++) setSensorBadge(sensorName('encoder', i), h ? h.encoders[i] : '');
  const degraded = !!(h && h.degraded);
  $('degraded-item').hidden = !degraded;
  const badge = $('degraded');
  if (badge.dataset.degraded !== String(degraded)) badge.dataset.degraded = String(degraded);
  setText('degraded', degradedBadgeText(h));
  const note = degradedNote(h);
  $('sensors-note').hidden = !note;
  setText('sensors-note', note);
}

function setSensorBadge(name, state) {
  const el = $(`sensor-${name}`);
  if (el.dataset.state !== state) {
    el.dataset.state = state;
    el.title = `${name}: ${stateWords(state)}`;
  }
  setCell(el, sensorBadgeText(name, state));
}

/** The mode badge; while no live data arrives it says the mode is the last one seen. */
function renderMode() {
  const mode = latest && typeof latest.mode === 'string' ? latest.mode : '—';
  const live = link && link.state === 'open';
  setText('mode', live || !latest ? mode : `${mode}? (stale)`);
  $('mode').dataset.mode = live ? mode : '';
}

function renderActiveGoal() {
  const id = latest ? latest.active_goal : null;
  const badge = $('active-goal-status');
  $('btn-cancel-active').disabled = id == null;
  if (id == null) {
    setText('active-goal', 'none');
    badge.hidden = true;
    return;
  }
  const g = goals.find((x) => String(x.id) === String(id));
  setText('active-goal', `#${id}${g && g.target ? ` → ${vecM(g.target)}` : ''}`);
  const status = g ? g.status : 'active';
  badge.hidden = false;
  setText('active-goal-status', status);
  badge.dataset.status = status;
}

function frame() {
  if (frameDirty) {
    frameDirty = false;
    renderState();
  }
  live.draw();
  preview.draw();
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);

// ---------- config, health ----------
async function loadConfig() {
  try {
    const r = await rest('GET', '/api/config');
    if (r.status !== 200 || !r.body || typeof r.body !== 'object') return;
    config = r.body;
    live.setConfig(config);
    if (!ppFilled) fillPlace();
    preview.setConfig(config);
    const info = [];
    if (config.disturbance) info.push(`disturbance ${config.disturbance}`);
    if (num(config.control_rate_hz) !== null) info.push(`control ${config.control_rate_hz} Hz`);
    if (num(config.l) !== null) info.push(`rod ${config.l} m`);
    setServerInfo('config', info.join(' · '));
    setRerun(config.rerun_web_url, 'config');
  } catch {
    /* server not reachable: retried on the next connection */
  }
}

async function loadHealth() {
  try {
    const r = await rest('GET', '/api/health');
    if (r.status === 200 && r.body && typeof r.body === 'object') {
      setServerInfo('health', r.body.plant ? `plant ${r.body.plant}` : '');
      faults.setPlant(typeof r.body.plant === 'string' ? r.body.plant : '');
      if (Array.isArray(r.body.controllers)) gains.setControllers(r.body.controllers);
      setRerun(r.body.rerun_web_url, 'health');
    }
    return r.status;
  } catch {
    return null;
  }
}

const rerunUrls = {};
function setRerun(url, from) {
  rerunUrls[from] = typeof url === 'string' && url ? url : null;
  const u = rerunUrls.config || rerunUrls.health;
  const a = $('rerun-link');
  a.hidden = !u;
  if (u) a.href = u;
}

const serverInfo = {};
function setServerInfo(from, text) {
  serverInfo[from] = text;
  setText('server-info', [serverInfo.health, serverInfo.gains, serverInfo.config].filter(Boolean).join(' · '));
}

// ---------- connection status ----------
function onStatus({ state, retryInMs, detail }) {
  const el = $('conn-status');
  el.dataset.state = state;
  const text = {
    connecting: 'connecting…',
    open: 'live',
    stalled: 'connected, no data for 3 s',
    closed: `disconnected, retry in ${((retryInMs || 0) / 1000).toFixed(1)} s`,
  }[state];
  setText('conn-text', text);
  const down = state === 'closed' || (state === 'connecting' && link && link.attempt > 0);
  $('banner').hidden = !down;
  document.body.classList.toggle('stale', state !== 'open');
  renderMode();
  if (state === 'closed') {
    // tell apart "server down" from "server up but the socket refused (token?)"
    loadHealth().then((st) => {
      if (link.state === 'open') return;
      setText(
        'banner-detail',
        st === 200
          ? 'The server answers but refused the live connection; if it was started with --token, check the bearer token below.'
          : `Server not reachable (${detail || 'no answer'}).`,
      );
    });
  }
  if (state === 'open') setText('banner-detail', '');
}

function onOpen() {
  refreshRole();
  loadConfig();
  live.prefill();
  loadHealth();
  gains.onOpen();
  refreshGoals();
  refreshPayloads();
  faults.refresh();
}

const link = new Link({ rate: 30, onState, onStatus, onOpen });

// ---------- commands ----------
async function run(op, body, what) {
  try {
    const r = await link.command(op, body);
    if (r.status >= 200 && r.status < 300) return r;
    log(`${what} refused (${r.status}): ${errorMessage(r)}`, 'error');
    return r;
  } catch (e) {
    log(`${what} failed: ${e.message}`, 'error');
    return null;
  }
}

// ---------- goals ----------
function parseGoals(body) {
  if (Array.isArray(body)) return body;
  if (body && Array.isArray(body.goals)) return body.goals;
  return null;
}

let goalsInFlight = false;
async function refreshGoals() {
  if (goalsInFlight) return;
  goalsInFlight = true;
  try {
    const r = await rest('GET', '/api/goals');
    const list = r.status === 200 ? parseGoals(r.body) : null;
    if (list) {
      goals = list;
      renderGoals();
      renderActiveGoal();
    }
  } catch {
    /* disconnected: the banner says so */
  } finally {
    goalsInFlight = false;
  }
}
setInterval(refreshGoals, 1000);

const OPEN_STATUSES = new Set(['queued', 'active']);

/** The legs of a goal, in order: [{target, action}] (action 'grip', 'release' or null). */
function goalLegs(g) {
  if (Array.isArray(g.waypoints) && g.waypoints.length) {
    return g.waypoints
      .filter((w) => w && Array.isArray(w.target))
      .map((w) => ({ target: w.target, action: typeof w.action === 'string' && w.action ? w.action : null }));
  }
  return Array.isArray(g.target) ? [{ target: g.target, action: null }] : [];
}

/** The target cell: one target; waypoints as "N waypoints → last"; legs with actions one per line, marked. */
function renderTargetCell(td, g) {
  const legs = goalLegs(g);
  const key = JSON.stringify(legs);
  if (td.dataset.key === key) return;
  td.dataset.key = key;
  td.replaceChildren();
  if (!legs.length) {
    td.textContent = '—';
  } else if (!legs.some((l) => l.action)) {
    td.textContent = legs.length > 1 ? `${legs.length} waypoints → ${vecM(legs[legs.length - 1].target)}` : vecM(legs[0].target);
  } else {
    const ol = document.createElement('ol');
    ol.className = 'legs';
    for (const l of legs) {
      const li = document.createElement('li');
      li.append(document.createTextNode(vecM(l.target)));
      if (l.action) {
        const a = document.createElement('span');
        a.className = 'act';
        a.dataset.action = l.action;
        a.textContent = l.action;
        li.append(' ', a);
      }
      ol.append(li);
    }
    td.append(ol);
  }
}

/** The placements cell: "a 12.3 µm" per release done. */
function renderPlacementsCell(td, g) {
  const list = Array.isArray(g.placements) ? g.placements.filter((p) => p && typeof p.name === 'string') : [];
  const key = JSON.stringify(list.map((p) => [p.name, p.error]));
  if (td.dataset.key === key) return;
  td.dataset.key = key;
  td.replaceChildren();
  if (!list.length) {
    td.textContent = '—';
    return;
  }
  list.forEach((p, i) => {
    const span = document.createElement('span');
    span.className = 'placement';
    span.dataset.payload = p.name;
    span.dataset.testid = `placement-${g.id}-${p.name}`;
    span.title = `set down at ${vecM(p.position)}, target ${vecM(p.target)}`;
    const b = document.createElement('b');
    b.textContent = p.name;
    span.append(b, ` ${smallLength(p.error)}`);
    if (i) td.append(document.createElement('br'));
    td.append(span);
  });
}

function renderGoals() {
  const body = $('goals-body');
  const shown = goals.slice(-20).reverse();
  syncRows(body, 'goal', shown, (tr, g, key) => {
    tr.innerHTML = '<td class="num"></td><td><span class="badge small"></span></td><td class="num"></td><td></td><td class="num"></td><td class="num"></td><td></td>';
    const btn = document.createElement('button');
    btn.type = 'button';
    btn.className = 'btn small';
    btn.textContent = 'Cancel';
    btn.setAttribute('aria-label', `Cancel goal ${key}`);
    btn.dataset.testid = `goal-cancel-${key}`;
    btn.addEventListener('click', () => cancelGoal(g.id));
    tr.cells[6].append(btn);
  }, (tr, g, key) => {
    tr.dataset.status = g.status;
    const cells = tr.cells;
    setCell(cells[0], `#${key}`);
    const badge = cells[1].firstChild;
    setCell(badge, String(g.status));
    badge.dataset.status = g.status;
    renderTargetCell(cells[2], g);
    setCell(cells[3], g.frame === 'connection_point' ? 'conn. point' : g.frame || 'reflector');
    setCell(cells[4], num(g.final_error) !== null ? smallLength(g.final_error) : Array.isArray(g.final_error) ? smallLength(norm(g.final_error)) : '—');
    renderPlacementsCell(cells[5], g);
    const btn = cells[6].firstChild;
    const hide = !OPEN_STATUSES.has(g.status);
    if (hide && document.activeElement === btn) $('goals-table').focus(); // keep keyboard focus in the table
    btn.hidden = hide;
  });
  if (!shown.length) body.innerHTML = '<tr class="empty"><td colspan="7">no goals yet</td></tr>';

  // planned path: active then queued goals, in the order they will run
  const l = config && num(config.l) !== null ? config.l : 0;
  const path = [];
  for (const g of goals) {
    if (!OPEN_STATUSES.has(g.status)) continue;
    for (const { target: t, action } of goalLegs(g)) {
      const cp = g.frame === 'connection_point';
      const label = `#${g.id}${cp ? ' (cp)' : ''}${action ? ` ${action}` : ''}`;
      path.push({ point: cp ? [t[0], t[1], t[2] - l] : t, label, active: g.status === 'active' });
    }
  }
  for (const v of views) v.setPath(path);
}

async function cancelGoal(id) {
  const r = await run('cancel', { id }, `Cancel of goal #${id}`);
  if (r && r.status < 300) log(`Goal #${id}: cancel requested (${r.body && r.body.status ? r.body.status : 'ok'}).`, 'ok');
  refreshGoals();
}

/**
 * Sends a goal over the link for form `form` (ids `${form}-form`,
 * `${form}-error`): the answer goes to the form's error box and the log
 * (`what` names it there, `accepted(id, status)` says what was accepted).
 */
async function sendGoal(form, body, what, accepted) {
  const err = `${form}-error`;
  try {
    const r = await link.command('goal', body);
    if (r.status >= 200 && r.status < 300) {
      showFormError(err, '', r.status);
      const id = r.body && r.body.id != null ? r.body.id : '?';
      $(`${form}-form`).dataset.lastGoal = String(id);
      log(accepted(id, r.body && r.body.status ? r.body.status : 'ok'), 'ok');
      preview.outdated(null, `Goal #${id} was sent since this preview.`);
      refreshGoals();
    } else {
      const msg = errorMessage(r);
      showFormError(err, msg, r.status);
      log(`${what} refused (${r.status}): ${msg}`, 'error');
    }
  } catch (e) {
    showFormError(err, `Not sent: ${e.message}`, null);
    log(`${what} not sent: ${e.message}`, 'error');
  }
}

/** The goal form's body (throws naming a field that is empty or not a number). */
function goalFormBody() {
  const body = { target: [readNumber('goal-x', 'x'), readNumber('goal-y', 'y'), readNumber('goal-z', 'z')], frame: $('goal-frame').value };
  const d = $('goal-duration').value.trim();
  if (d !== '') body.duration = readNumber('goal-duration', 'duration');
  return body;
}

$('goal-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const body = formBody('goal-error', goalFormBody);
  if (!body) return;
  const btn = $('goal-submit');
  btn.disabled = true;
  try {
    await sendGoal('goal', body, 'Goal', (id, st) => `Goal #${id} to ${vecM(body.target)} (${body.frame}) accepted: ${st}.`);
  } finally {
    btn.disabled = false;
  }
});

$('goal-preview').addEventListener('click', () => {
  const body = formBody('goal-error', goalFormBody);
  if (!body) return;
  preview.ask('goal', body, `goal to ${vecM(body.target)}${body.frame === 'connection_point' ? ' (conn. point)' : ''}`);
});
$('goal-form').addEventListener('input', () => preview.outdated('goal', 'The goal form changed since this preview: press Preview again.'));

$('goal-fill').addEventListener('click', () => {
  if (!latest) return;
  const cpFrame = $('goal-frame').value === 'connection_point';
  const p = cpFrame ? latest.connection_point : latest.reflector;
  if (!Array.isArray(p)) return;
  ['goal-x', 'goal-y', 'goal-z'].forEach((id, i) => ($(id).value = p[i].toFixed(4)));
  preview.outdated('goal', 'The goal form changed since this preview: press Preview again.');
});

$('btn-cancel-active').addEventListener('click', () => {
  if (latest && latest.active_goal != null) cancelGoal(latest.active_goal);
});

$('btn-stop').addEventListener('click', async () => {
  const r = await run('stop', {}, 'Stop');
  if (r && r.status < 300) log('Stop: every goal canceled, holding where the reflector comes to rest.', 'ok');
  refreshGoals();
});

$('btn-recover').addEventListener('click', async () => {
  const r = await run('recover', {}, 'Recover');
  if (r && r.status < 300) log('Recover accepted.', 'ok');
});

// ---------- payloads, pick and place ----------
let payloadsInFlight = false;
let payloadsAgain = false;
async function refreshPayloads() {
  if (payloadsInFlight) {
    payloadsAgain = true; // a grip or release while a poll was out: ask once more after it
    return;
  }
  payloadsInFlight = true;
  try {
    const r = await rest('GET', '/api/payloads');
    if (r.status === 200 && Array.isArray(r.body)) {
      payloads = r.body.filter((p) => p && typeof p.name === 'string');
      for (const v of views) v.setPayloads(payloads);
      renderPayloadRows();
      renderPayloadChoices();
    }
  } catch {
    /* disconnected: the banner says so */
  } finally {
    payloadsInFlight = false;
    if (payloadsAgain) {
      payloadsAgain = false;
      refreshPayloads();
    }
  }
}
setInterval(refreshPayloads, 1000);

/** Held by the state's `payload` when frames carry it, else by the polled `held`. */
function isHeld(p) {
  return latest && 'payload' in latest ? latest.payload === p.name : p.held === true;
}

/** The payloads table in the state panel: mass, and where each rests (the held one: at the reflector). */
function renderPayloadRows() {
  const body = $('payloads-body');
  if (!payloads.length) {
    if (!body.querySelector('tr.empty')) body.innerHTML = '<tr class="empty"><td colspan="5">the cell has no payloads</td></tr>';
    return;
  }
  body.querySelector('tr.empty')?.remove();
  const rows = new Map([...body.querySelectorAll('tr[data-payload]')].map((tr) => [tr.dataset.payload, tr]));
  let prev = null;
  for (const p of payloads) {
    let tr = rows.get(p.name);
    if (!tr) {
      tr = document.createElement('tr');
      tr.dataset.payload = p.name;
      tr.dataset.testid = `payload-${p.name}`;
      tr.innerHTML = '<th scope="row"></th><td class="num"></td><td class="num"></td><td class="num"></td><td class="num"></td>';
    }
    rows.delete(p.name);
    const held = isHeld(p);
    const pos = held && latest && Array.isArray(latest.reflector) ? latest.reflector : p.position;
    tr.dataset.held = String(held);
    setCell(tr.cells[0], held ? `${p.name} (held)` : p.name);
    setCell(tr.cells[1], fixed(p.mass, 3));
    for (let i = 0; i < 3; i++) setCell(tr.cells[2 + i], mm(Array.isArray(pos) ? pos[i] : null));
    const want = prev ? prev.nextSibling : body.firstChild;
    if (want !== tr) body.insertBefore(tr, want);
    prev = tr;
  }
  for (const tr of rows.values()) tr.remove();
}

/** Where the reflector rests at the start: the config's start (a connection point) less the rod. */
function home() {
  const st = config && Array.isArray(config.start) ? config.start : null;
  const l = config ? num(config.l) : null;
  if (!st || st.length !== 3 || !st.every((x) => num(x) !== null) || l === null) return null;
  return [st[0], st[1], st[2] - l];
}

/** `p` turned by 120° about the vertical through `axis` (the next pad round the cell). */
function nextSpot(p, axis) {
  const a = (2 * Math.PI) / 3;
  const x = p[0] - axis[0];
  const y = p[1] - axis[1];
  return [axis[0] + x * Math.cos(a) - y * Math.sin(a), axis[1] + x * Math.sin(a) + y * Math.cos(a), p[2]];
}

/** The payload select; keeps the choice. Fills the place target the first time a payload is chosen. */
function renderPayloadChoices() {
  const sel = $('pp-payload');
  const want = payloads.map((p) => `${p.name}${isHeld(p) ? ' (held)' : ''}`);
  const have = [...sel.options].map((o) => o.textContent);
  if (JSON.stringify(want) !== JSON.stringify(have)) {
    const keep = sel.value;
    sel.replaceChildren(
      ...payloads.map((p, i) => {
        const o = document.createElement('option');
        o.value = p.name;
        o.textContent = want[i];
        return o;
      }),
    );
    if (!payloads.length) sel.append(new Option('no payloads', ''));
    if (payloads.some((p) => p.name === keep)) sel.value = keep;
  }
  $('pp-submit').disabled = !payloads.length;
  $('pp-preview').disabled = !payloads.length;
  renderPickFrom();
  if (!ppFilled && payloads.length) fillPlace();
}

let ppFilled = false;
function selectedPayload() {
  return payloads.find((p) => p.name === $('pp-payload').value) || null;
}
function renderPickFrom() {
  const p = selectedPayload();
  setText('pp-from', !p || !Array.isArray(p.position) ? '' : isHeld(p) ? `${p.name} is held now: release it first` : `picked where it rests, at ${vecM(p.position)}`);
}
/** Suggests the place target: the spot 120° further round the start, as examples/pick_and_place.py does. */
function fillPlace() {
  const p = selectedPayload();
  const h = home();
  if (!p || !Array.isArray(p.position) || !h) return; // retried once the config is in
  const spot = nextSpot(p.position, h);
  ['pp-x', 'pp-y', 'pp-z'].forEach((id, i) => ($(id).value = spot[i].toFixed(4)));
  ppFilled = true;
}
$('pp-payload').addEventListener('change', () => {
  renderPickFrom();
  fillPlace();
});

/**
 * The pick-and-place form's goal: grip where the chosen payload rests, release
 * at the place target, return to the start. {name, body}; throws saying what is missing.
 */
function ppFormBody() {
  const p = selectedPayload();
  if (!p || !Array.isArray(p.position)) throw new Error('choose a payload');
  const h = home();
  if (!h) throw new Error('the start is not known yet (GET /api/config has not answered)');
  const place = ['pp-x', 'pp-y', 'pp-z'].map((id, i) => readNumber(id, `place ${'xyz'[i]}`));
  return {
    name: p.name,
    body: {
      waypoints: [
        { target: p.position, action: 'grip' },
        { target: place, action: 'release' },
        { target: h },
      ],
    },
  };
}

$('pp-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  const pp = formBody('pp-error', ppFormBody);
  if (!pp) return;
  const { name, body } = pp;
  const btn = $('pp-submit');
  btn.disabled = true;
  try {
    const [pick, place] = body.waypoints;
    await sendGoal('pp', body, 'Pick & place', (id, st) => `Goal #${id}: pick ${name} at ${vecM(pick.target)}, place at ${vecM(place.target)}, return: ${st}.`);
  } finally {
    btn.disabled = !payloads.length;
  }
});

$('pp-preview').addEventListener('click', () => {
  const pp = formBody('pp-error', ppFormBody);
  if (!pp) return;
  preview.ask('pp', pp.body, `pick ${pp.name}, place at ${vecM(pp.body.waypoints[1].target)}`, () => payloads.length > 0);
});
$('pp-form').addEventListener('input', () => preview.outdated('pp', 'The pick & place form changed since this preview: press Preview again.'));

// ---------- preview ----------
const preview = initPreview({ link, log, views });

// ---------- gains ----------
const gains = initGains({ link, log, state: () => latest, setInfo: (text) => setServerInfo('gains', text) });

// ---------- sensor faults (simulated plant) ----------
const faults = initFaults({ log });

// ---------- token ----------
$('token').value = getToken();
$('token-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  setToken($('token').value.trim());
  log(getToken() ? 'Token saved for this tab; reconnecting.' : 'Token cleared; reconnecting.', 'info');
  link.reconnect();
});

// ---------- start ----------
initCalibration((text, ok) => log(text, ok ? 'ok' : 'error'));
loadConfig();
refreshPayloads();
link.connect();
