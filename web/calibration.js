// The calibration panel (POST/GET/DELETE /api/calibration, /apply) and the
// model-fidelity banner (the state's model_residual).
//
// The panel shows the newest calibration: its progress while it runs (pose
// of poses, the step), the before/after table with sigmas once it has
// succeeded, and why it was aborted otherwise. It polls GET /api/calibration
// every second while one runs, every 5 s otherwise. Apply replaces the
// model; the banner says when the model no longer fits the machine. The
// on-line line (GET /api/calibration/online, polled alike) says whether
// the rests of ordinary goals flag the geometry, and offers its proposal.
import { rest, errorMessage } from './link.js';

const $ = (id) => document.getElementById(id);
const STEP_WORDS = { poses: 'moving to a pose and waiting until the readings are still', swing: 'recording the pendulum\'s swing', fitting: 'fitting the parameters' };
let newest = null;
let timer = null;
let log = () => {};

/** Wires the panel; `logLine(text, ok)` writes to the page's command log. */
export function initCalibration(logLine) {
  if (typeof logLine === 'function') log = logLine;
  $('calibration-form').addEventListener('submit', (ev) => {
    ev.preventDefault();
    start();
  });
  $('btn-cal-cancel').addEventListener('click', () => act('DELETE', '', 'canceled'));
  $('btn-cal-apply').addEventListener('click', () => act('POST', '/apply', 'applied: the model in use is the calibrated one'));
  $('btn-cal-online-apply').addEventListener('click', applyOnline);
  poll();
}

/** The model-fidelity line and banner, from a state frame. */
export function showFidelity(s) {
  const r = s && s.model_residual;
  const el = $('fidelity');
  const banner = $('model-banner');
  if (!r || typeof r !== 'object') {
    el.textContent = '—';
    banner.hidden = true;
    return;
  }
  const um = (m) => (Number.isFinite(m) ? `${(m * 1e6).toFixed(0)} µm` : '—');
  const words = r.consistent === true ? 'consistent' : r.consistent === false ? 'NOT consistent' : 'not judged now';
  el.dataset.consistent = String(r.consistent);
  el.textContent = `${words} (misfit ${um(r.misfit_m)}, cables ${um(r.cables_m)}, trackers ${um(r.trackers_m)})`;
  banner.hidden = r.consistent !== false;
  $('model-banner-detail').textContent = `the cables and the trackers disagree by ${um(r.misfit_m)}.`;
}

function parameters() {
  return [...document.querySelectorAll('input[name="cal-param"]')].filter((c) => c.checked).map((c) => c.value);
}

async function start() {
  const poses = Number($('cal-poses').value);
  const body = { poses, parameters: parameters() };
  const r = await rest('POST', '/api/calibration', body);
  if (r.status === 201) {
    log(`calibration ${r.body.id} ${r.body.status}`, true);
    show(r.body);
  } else {
    log(`calibration refused: ${errorMessage(r)}`, false);
    setStatus(`Refused: ${errorMessage(r)}`);
  }
  schedule();
}

async function act(method, suffix, done) {
  if (!newest) return;
  const r = await rest(method, `/api/calibration/${newest.id}${suffix}`);
  if (r.status === 200) {
    log(`calibration ${newest.id} ${done}`, true);
  } else {
    log(`calibration ${newest.id}: ${errorMessage(r)}`, false);
    setStatus(`calibration ${newest.id}: ${errorMessage(r)}`);
  }
  await poll();
}

function schedule() {
  if (timer) clearTimeout(timer);
  timer = setTimeout(poll, newest && newest.status === 'running' ? 1000 : 5000);
}

async function poll() {
  try {
    const r = await rest('GET', '/api/calibration');
    if (r.status === 200 && Array.isArray(r.body) && r.body.length) show(r.body[r.body.length - 1]);
    const o = await rest('GET', '/api/calibration/online');
    if (o.status === 200) showOnline(o.body);
  } catch {
    /* disconnected: the banner says so */
  }
  schedule();
}

/** The on-line estimate's line: flagged or not, the proposal and what moved. */
function showOnline(o) {
  const el = $('cal-online');
  el.dataset.flagged = String(o.flagged);
  el.dataset.proposal = String(o.proposal);
  const moved = (o.parameters || [])
    .filter((p) => Math.abs(p.identified - p.model) > 1e-6)
    .map((p) => `${p.name} ${((p.identified - p.model) * 1e3).toFixed(3)} mm (σ ${(p.sigma * 1e3).toFixed(3)})`);
  const head = o.proposal ? 'On-line estimate: a correction is proposed' : o.flagged ? 'On-line estimate: the model no longer fits' : 'On-line estimate: the model fits';
  el.textContent = `${head}; ${o.readings} rest readings. ${o.reason || ''}${o.proposal && moved.length ? ` Moves: ${moved.join(', ')}.` : ''}`;
  $('btn-cal-online-apply').hidden = !o.proposal;
}

async function applyOnline() {
  const r = await rest('POST', '/api/calibration/online/apply');
  if (r.status === 200) {
    log('on-line correction applied: the model in use has the proposed pulleys and zeros', true);
  } else {
    log(`on-line correction: ${errorMessage(r)}`, false);
    setStatus(`On-line correction refused: ${errorMessage(r)}`);
  }
  await poll();
}

function setStatus(text) {
  $('cal-status').textContent = text;
}

function fmt(name, v) {
  if (!Number.isFinite(v)) return '—';
  return /^m[12]$/.test(name) ? `${v.toFixed(4)} kg` : `${(v * 1e3).toFixed(3)} mm`;
}

function cell(text, cls) {
  const c = document.createElement('td');
  if (cls) c.className = cls;
  c.textContent = text;
  return c;
}

function show(c) {
  newest = c;
  const running = c.status === 'running';
  $('btn-cal-cancel').hidden = !running;
  $('btn-calibrate').disabled = running;
  $('btn-cal-apply').hidden = !(c.status === 'succeeded' && c.applied == null);
  const prog = $('cal-progress');
  prog.hidden = !running;
  prog.max = c.poses || 1;
  prog.value = c.pose || 0;
  $('calibration').dataset.status = c.status;
  if (running) {
    setStatus(`Calibration ${c.id}: pose ${c.pose} of ${c.poses}, ${STEP_WORDS[c.step] || c.step || ''}`);
  } else if (c.status === 'succeeded') {
    setStatus(`Calibration ${c.id} succeeded${c.applied != null ? ' and is applied' : ': apply it to use the identified model'}.`);
  } else {
    setStatus(`Calibration ${c.id} ${c.status}: ${c.reason || 'no reason given'}. The model is as it was.`);
  }
  const res = c.result;
  const table = $('cal-table');
  const summary = $('cal-summary');
  table.hidden = !res;
  summary.hidden = !res;
  if (!res) return;
  const mm = (m) => (Number.isFinite(m) ? `${(m * 1e3).toFixed(3)} mm` : '—');
  summary.textContent = `residuals before: cables ${mm(res.residual_rms_before?.cables_m)}, trackers ${mm(res.residual_rms_before?.trackers_m)}; after: cables ${mm(res.residual_rms_after?.cables_m)}, trackers ${mm(res.residual_rms_after?.trackers_m)}; condition number ${Number(res.condition_number).toFixed(0)}; ${res.duration_s?.toFixed?.(1)} s; ` + (res.unidentifiable?.length ? `cannot tell apart (kept at the model's values): ${res.unidentifiable.join('; ')}` : 'every parameter identified');
  const rows = (res.parameters || []).map((p) => {
    const tr = document.createElement('tr');
    tr.dataset.param = p.name;
    tr.append(cell(p.name), cell(fmt(p.name, p.model), 'num'), cell(fmt(p.name, p.identified), 'num'), cell(fmt(p.name, p.identified - p.model), 'num'), cell(fmt(p.name, p.sigma), 'num'));
    return tr;
  });
  $('cal-body').replaceChildren(...rows);
}
