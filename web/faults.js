// The sensor fault panel (simulated plant): the inject form, its presets and
// the list of the last faults.
//
// `POST /api/sim/faults` injects a fault into a sensor of the simulated plant;
// `GET /api/sim/faults` lists them. No WebSocket op: REST, with the bearer
// token like every REST call. Offered only when `GET /api/health` says plant
// `sim` (a hardware server answers 409 not_simulated). The list is read after
// each inject, whenever the state's `sensors` change, on each (re)connection,
// and every second while a fault is active.
import { rest, errorMessage } from './link.js';
import { fixed } from './format.js';
import { $, coalesced, setCell, setText, showFormError, syncRows } from './dom.js';
import { sensorName, faultBody, faultText, faultSpan, KIND_TEXT, WITH_MAGNITUDE, TRACKERS, ENCODERS } from './sensors.js';

const FAULT_ROWS = 10;
const FAULT_POLL_MS = 1000;

/**
 * Wires the panel; `log(text, kind)` writes to the command log. Returns
 * `setPlant(plant)` (from `GET /api/health`), `onState(frame)` (each state
 * frame) and `refresh()` (reads the list again).
 */
export function initFaults({ log }) {
  let plant = null; // 'sim', 'udp', … ; null: not known yet
  let faults = []; // GET /api/sim/faults
  let lastSensorsKey; // the state's `sensors` last seen, as JSON (undefined before the first frame)
  let timer = null;

  function setPlant(p) {
    if (p === plant) return;
    plant = p;
    renderAvailability();
    if (plant === 'sim') refresh();
  }

  /** A sensor changed state (a fault began or ended, maybe injected elsewhere): the list is stale. */
  function onState(s) {
    const key = JSON.stringify(s.sensors ?? null);
    if (key !== lastSensorsKey) {
      if (lastSensorsKey !== undefined) refresh();
      lastSensorsKey = key;
    }
  }

  /** The form is usable on the simulated plant only; elsewhere it says why. */
  function renderAvailability(detail) {
    const sim = plant === 'sim';
    $('fault-fieldset').disabled = !sim;
    $('fault-form').dataset.plant = plant || '';
    setText(
      'fault-hint',
      detail ||
        (sim
          ? 'Faults act on the simulated plant’s sensor readings, in simulated time: watch the sensor badges and the estimate ride through.'
          : plant === null
            ? 'Checking the plant…'
            : `Fault injection needs the simulated plant: this server drives ${plant ? `plant “${plant}” (hardware)` : 'a plant it does not name'}.`),
    );
  }

  /** The index choices of the chosen sensor (T1–T4 or E1–E3, 0-based values); keeps the index when it exists. */
  function renderIndexChoices() {
    const sensor = $('fault-sensor').value;
    const sel = $('fault-index');
    const keep = sel.value;
    const n = sensor === 'encoder' ? ENCODERS : TRACKERS;
    sel.replaceChildren(...Array.from({ length: n }, (_, i) => new Option(sensorName(sensor, i), String(i))));
    sel.value = Number(keep) < n ? keep : '0';
    // an encoder has no beam: its "beam loss" is a reading lost
    $('fault-kind').querySelector('option[value="beam_loss"]').textContent = sensor === 'encoder' ? 'reading lost' : KIND_TEXT.beam_loss;
  }

  /** Magnitude only for the kinds that take one. */
  function renderMagnitude() {
    $('fault-magnitude').disabled = !WITH_MAGNITUDE.has($('fault-kind').value);
  }

  function formFaultBody() {
    return faultBody({
      sensor: $('fault-sensor').value,
      index: $('fault-index').value,
      kind: $('fault-kind').value,
      duration: $('fault-duration').value,
      magnitudeMm: $('fault-magnitude').value,
    });
  }

  /**
   * Injects `bodies` one after the other; stops at the first refusal, whose
   * message (naming the field) goes under the form and to the log.
   */
  async function inject(bodies) {
    showFormError('fault-error', '', null);
    const buttons = [...$('fault-form').querySelectorAll('button')];
    for (const b of buttons) b.disabled = true;
    try {
      for (const body of bodies) {
        const name = sensorName(body.sensor, body.index);
        const r = await rest('POST', '/api/sim/faults', body);
        if (r.status >= 200 && r.status < 300 && r.body && typeof r.body === 'object') {
          $('fault-form').dataset.lastFault = String(r.body.id);
          log(`Fault #${r.body.id} on ${name}: ${faultText(r.body)}, from t = ${fixed(r.body.start, 2)} s.`, 'ok');
          continue;
        }
        const msg = errorMessage(r);
        showFormError('fault-error', msg, r.status);
        log(`Fault on ${name} refused (${r.status}): ${msg}`, 'error');
        if (r.status === 409 && r.body && r.body.error === 'not_simulated') {
          plant = 'not_simulated'; // the server says so, whatever the health said
          renderAvailability(`Fault injection needs the simulated plant: ${msg}`);
        }
        break;
      }
    } catch (e) {
      showFormError('fault-error', `Not sent: ${e.message}`, null);
      log(`Fault not sent: ${e.message}`, 'error');
    } finally {
      for (const b of buttons) b.disabled = false;
      refresh();
    }
  }

  /** Reads the list; polls again every second while a fault is active. */
  const refresh = coalesced(async () => {
    clearTimeout(timer);
    timer = null;
    if (plant !== 'sim') return;
    try {
      const r = await rest('GET', '/api/sim/faults');
      if (r.status === 200 && Array.isArray(r.body)) {
        faults = r.body.filter((f) => f && typeof f === 'object' && f.id != null);
        renderFaults();
      }
    } catch {
      /* disconnected: the banner says so */
    }
    if (faults.some((f) => f.active === true)) timer = setTimeout(refresh, FAULT_POLL_MS);
  });

  /** The faults table: the last ten, newest first, the active ones highlighted. */
  function renderFaults() {
    const body = $('faults-body');
    const shown = [...faults].sort((a, b) => Number(b.id) - Number(a.id)).slice(0, FAULT_ROWS);
    if (!shown.length) {
      if (!body.querySelector('tr.empty')) body.innerHTML = '<tr class="empty"><td colspan="5">none injected</td></tr>';
      return;
    }
    syncRows(body, 'fault', shown, (tr) => {
      tr.innerHTML = '<td class="num"></td><td></td><td></td><td class="num"></td><td><span class="badge small"></span></td>';
    }, (tr, f, key) => {
      const active = f.active === true;
      tr.dataset.active = String(active);
      setCell(tr.cells[0], `#${key}`);
      setCell(tr.cells[1], sensorName(f.sensor, f.index));
      setCell(tr.cells[2], faultText(f));
      setCell(tr.cells[3], faultSpan(f));
      const badge = tr.cells[4].firstChild;
      setCell(badge, active ? 'active' : 'ended');
      badge.dataset.status = active ? 'fault-active' : 'fault-ended';
    });
  }

  $('fault-sensor').addEventListener('change', renderIndexChoices);
  $('fault-kind').addEventListener('change', renderMagnitude);
  $('fault-form').addEventListener('input', () => showFormError('fault-error', '', null));
  $('fault-form').addEventListener('submit', (ev) => {
    ev.preventDefault();
    let body;
    try {
      body = formFaultBody();
    } catch (e) {
      showFormError('fault-error', e.message, null);
      return;
    }
    inject([body]);
  });
  for (const btn of $('fault-form').querySelectorAll('button[data-preset]')) {
    btn.addEventListener('click', () => inject(JSON.parse(btn.dataset.preset)));
  }

  renderIndexChoices();
  renderMagnitude();
  renderAvailability();
  return { setPlant, onState, refresh };
}
