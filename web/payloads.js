// The payloads and the pick & place form: the cell's payloads from
// `GET /api/payloads` (polled every second, and again at once when the
// state's `payload` changes: a grip or a release) in the state card's table
// and in the views; the form sends one goal of three legs (grip where the
// payload rests, release at the place target, back to the start) or asks
// for its preview.
import { rest } from './link.js';
import { mm, fixed, vecM, num } from './format.js';
import { $, coalesced, setCell, setText, readNumber, formBody } from './dom.js';

const POLL_MS = 1000;

/** `p` turned by 120° about the vertical through `axis` (the next pad round the cell). */
function nextSpot(p, axis) {
  const a = (2 * Math.PI) / 3;
  const x = p[0] - axis[0];
  const y = p[1] - axis[1];
  return [axis[0] + x * Math.cos(a) - y * Math.sin(a), axis[1] + x * Math.sin(a) + y * Math.cos(a), p[2]];
}

/**
 * Wires the payloads. `state()` is the latest state frame, `config()` the
 * latest `GET /api/config` (the start and the rod length), `views` the
 * RobotViews the payloads are drawn in, `sendGoal` the goals' (goals.js),
 * `preview` the preview card (preview.js). Polls the list every second.
 * Returns `refresh()`, `onState(frame)` (each frame: a grip or a release
 * reads the list again), `render(frame)` (the table, once per animation
 * frame) and `onConfig()` (the config came in: the place target can be
 * suggested).
 */
export function initPayloads({ state, config, views, sendGoal, preview }) {
  let payloads = []; // GET /api/payloads: [{name, mass, position, held}]
  let lastHeld; // the state's `payload` last seen (undefined before the first frame)
  let filled = false; // the place target was suggested once

  // A grip or release while a poll was out asks once more after it.
  const refresh = coalesced(async () => {
    try {
      const r = await rest('GET', '/api/payloads');
      if (r.status === 200 && Array.isArray(r.body)) {
        payloads = r.body.filter((p) => p && typeof p.name === 'string');
        for (const v of views) v.setPayloads(payloads);
        renderRows();
        renderChoices();
      }
    } catch {
      /* disconnected: the banner says so */
    }
  });

  /** A grip or a release: the polled list is stale at once. */
  function onState(s) {
    const held = typeof s.payload === 'string' ? s.payload : null;
    if (held !== lastHeld) {
      lastHeld = held;
      refresh();
    }
  }

  /** Held by the state's `payload` when frames carry it, else by the polled `held`. */
  function isHeld(p) {
    const latest = state();
    return latest && 'payload' in latest ? latest.payload === p.name : p.held === true;
  }

  /** The payloads table in the state panel: mass, and where each rests (the held one: at the reflector). */
  function renderRows() {
    const body = $('payloads-body');
    if (!payloads.length) {
      if (!body.querySelector('tr.empty')) body.innerHTML = '<tr class="empty"><td colspan="5">the cell has no payloads</td></tr>';
      return;
    }
    body.querySelector('tr.empty')?.remove();
    const rows = new Map([...body.querySelectorAll('tr[data-payload]')].map((tr) => [tr.dataset.payload, tr]));
    const latest = state();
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
    const c = config();
    const st = c && Array.isArray(c.start) ? c.start : null;
    const l = c ? num(c.l) : null;
    if (!st || st.length !== 3 || !st.every((x) => num(x) !== null) || l === null) return null;
    return [st[0], st[1], st[2] - l];
  }

  /** The payload select; keeps the choice. Fills the place target the first time a payload is chosen. */
  function renderChoices() {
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
    if (!filled && payloads.length) fillPlace();
  }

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
    filled = true;
  }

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

  $('pp-payload').addEventListener('change', () => {
    renderPickFrom();
    fillPlace();
  });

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

  setInterval(refresh, POLL_MS);
  return {
    refresh,
    onState,
    render: renderRows,
    onConfig() {
      if (!filled) fillPlace();
    },
  };
}
