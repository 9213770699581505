// The live readouts: the top bar (simulated time, mode, held payload,
// saturation light, degraded badge), the fault banner and the state card
// (active goal aside: goals.js; payloads: payloads.js): errors, positions,
// cable forces and lengths, angles, deadline misses, the mass estimate and
// the sensor badges.
import { mm, smallLength, mrad, fixed, norm } from './format.js';
import { $, setCell, setText } from './dom.js';
import { sensorHealth, sensorName, sensorBadgeText, stateWords, degradedNote, degradedBadgeText, TRACKERS, ENCODERS } from './sensors.js';

const SATURATION_RECENT_MS = 5000;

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

/**
 * `link` says whether live data arrives, `state()` is the latest state frame.
 * Returns `onState(frame)` (each frame: remembers the last saturation),
 * `render(frame)` (once per animation frame) and `renderMode()` (the mode
 * badge, also when the connection changes).
 */
export function initStatus({ link, state }) {
  let lastSaturation = null; // {t: sim time, wall: ms}

  function onState(s) {
    if (s.saturated === true) lastSaturation = { t: s.time, wall: performance.now() };
  }

  /** The mode badge; while no live data arrives it says the mode is the last one seen. */
  function renderMode() {
    const latest = state();
    const mode = latest && typeof latest.mode === 'string' ? latest.mode : '—';
    const live = link.state === 'open';
    setText('mode', live || !latest ? mode : `${mode}? (stale)`);
    $('mode').dataset.mode = live ? mode : '';
  }

  function render(s) {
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
    // A burst of frames that fail the link's MAC, replay or pinning check:
    // a warning, never a fault (a stranger must not stop the cell at will).
    const l = s.link;
    const rejecting = !!(l && l.rejecting);
    $('link-banner').hidden = !rejecting;
    setText(
      'link-banner-detail',
      rejecting
        ? `${l.rejected} frames rejected so far (a wrong key, a replay or another sender): someone may be trying to command the cell; none of them is acted on, the link goes on with the frames that pass.`
        : '',
    );

    // saturation: lit now, or recently (a tick-level flag is easy to miss at 30 frames/s)
    const sat = $('saturation');
    const recent = lastSaturation && performance.now() - lastSaturation.wall < SATURATION_RECENT_MS;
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
    renderSensors(s.sensors);
  }

  return { onState, render, renderMode };
}
