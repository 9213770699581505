// cabletwin operator page: wires the live link, the views, the plots and the forms.
import { Link, getToken, setToken } from './link.js';
import { refreshRole } from './audit.js';
import { initCalibration, showFidelity } from './calibration.js';
import { mm, smallLength, mrad, fixed, norm, num } from './format.js';
import { createLog } from './log.js';
import { initServerInfo } from './serverinfo.js';
import { initFaults } from './faults.js';
import { initGains } from './gainspanel.js';
import { initLive } from './live.js';
import { initPreview } from './preview.js';
import { initGoals } from './goals.js';
import { initPayloads } from './payloads.js';
import { $, setCell, setText } from './dom.js';
import { sensorHealth, sensorName, sensorBadgeText, stateWords, degradedNote, degradedBadgeText, TRACKERS, ENCODERS } from './sensors.js';

let latest = null;
let frameDirty = false;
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
  payloads.onState(s);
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
  payloads.render(s);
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
const server = initServerInfo({
  onConfig: (config) => {
    live.setConfig(config);
    payloads.onConfig();
    preview.setConfig(config);
  },
  onHealth: (health) => {
    faults.setPlant(typeof health.plant === 'string' ? health.plant : '');
    if (Array.isArray(health.controllers)) gains.setControllers(health.controllers);
  },
});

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
    server.loadHealth().then((st) => {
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
  server.loadConfig();
  live.prefill();
  server.loadHealth();
  gains.onOpen();
  goals.refresh();
  payloads.refresh();
  faults.refresh();
}

const link = new Link({ rate: 30, onState, onStatus, onOpen });

// ---------- preview ----------
const preview = initPreview({ link, log, views });

// ---------- goals ----------
const goals = initGoals({ link, log, state: () => latest, config: server.config, views, preview });

// ---------- payloads, pick and place ----------
const payloads = initPayloads({ state: () => latest, config: server.config, views, sendGoal: goals.sendGoal, preview });

// ---------- gains ----------
const gains = initGains({ link, log, state: () => latest, setInfo: (text) => server.setInfo('gains', text) });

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
server.loadConfig();
payloads.refresh();
link.connect();
