// cabletwin operator page: wires the live link, the views, the plots and the forms.
import { Link, rest, getToken, setToken } from './link.js';
import { refreshRole } from './audit.js';
import { initCalibration, showFidelity } from './calibration.js';
import { mm, smallLength, mrad, fixed, norm, vecM, num } from './format.js';
import { createLog } from './log.js';
import { initFaults } from './faults.js';
import { initGains } from './gainspanel.js';
import { initLive } from './live.js';
import { initPreview } from './preview.js';
import { initGoals } from './goals.js';
import { $, setCell, setText, showFormError, readNumber, formBody } from './dom.js';
import { sensorHealth, sensorName, sensorBadgeText, stateWords, degradedNote, degradedBadgeText, TRACKERS, ENCODERS } from './sensors.js';

let config = null;
let latest = null;
let frameDirty = false;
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
  goals.render(s);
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
  goals.refresh();
  refreshPayloads();
  faults.refresh();
}

const link = new Link({ rate: 30, onState, onStatus, onOpen });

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
    await goals.sendGoal('pp', body, 'Pick & place', (id, st) => `Goal #${id}: pick ${name} at ${vecM(pick.target)}, place at ${vecM(place.target)}, return: ${st}.`);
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

// ---------- goals ----------
const goals = initGoals({ link, log, state: () => latest, config: () => config, views, preview });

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
