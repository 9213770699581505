// The goals: the table of the last 20 from `GET /api/goals` (refreshed every
// second, newest first, a cancel button for queued and active ones), the
// planned path through the open goals' targets in the views, the active goal
// in the state card, the goal form (send, preview, fill with the position
// now), and Stop and Recover.
import { rest, errorMessage } from './link.js';
import { smallLength, norm, vecM, num } from './format.js';
import { $, setCell, setText, showFormError, readNumber, formBody, syncRows } from './dom.js';

const SHOWN = 20;
const POLL_MS = 1000;
const OPEN_STATUSES = new Set(['queued', 'active']);

function parseGoals(body) {
  if (Array.isArray(body)) return body;
  if (body && Array.isArray(body.goals)) return body.goals;
  return null;
}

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

/** The goal form's body (throws naming a field that is empty or not a number). */
function goalFormBody() {
  const body = { target: [readNumber('goal-x', 'x'), readNumber('goal-y', 'y'), readNumber('goal-z', 'z')], frame: $('goal-frame').value };
  const d = $('goal-duration').value.trim();
  if (d !== '') body.duration = readNumber('goal-duration', 'duration');
  const profile = $('goal-profile').value;
  if (profile !== '') body.profile = profile;
  return body;
}

/**
 * Wires the goals. `link` sends the commands, `log(text, kind)` writes to the
 * command log, `state()` is the latest state frame, `config()` the latest
 * `GET /api/config` (the rod length, for targets of the connection point),
 * `views` the RobotViews the planned path is drawn in, `preview` the preview
 * card (preview.js). Polls the list every second. Returns `refresh()`,
 * `render(frame)` (the active goal, once per animation frame) and
 * `sendGoal(form, body, what, accepted)`, which the pick & place form uses too.
 */
export function initGoals({ link, log, state, config, views, preview }) {
  let goals = []; // GET /api/goals, oldest first
  let inFlight = false;

  /** A command over the link; a refusal or a failure goes to the log. null when not sent. */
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

  async function refresh() {
    if (inFlight) return;
    inFlight = true;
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
      inFlight = false;
    }
  }

  function renderGoals() {
    const body = $('goals-body');
    const shown = goals.slice(-SHOWN).reverse();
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
    const c = config();
    const l = c && num(c.l) !== null ? c.l : 0;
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

  /** The active goal in the state card, with its status; the cancel button only while there is one. */
  function renderActiveGoal() {
    const latest = state();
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

  async function cancelGoal(id) {
    const r = await run('cancel', { id }, `Cancel of goal #${id}`);
    if (r && r.status < 300) log(`Goal #${id}: cancel requested (${r.body && r.body.status ? r.body.status : 'ok'}).`, 'ok');
    refresh();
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
        refresh();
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
    const latest = state();
    if (!latest) return;
    const cpFrame = $('goal-frame').value === 'connection_point';
    const p = cpFrame ? latest.connection_point : latest.reflector;
    if (!Array.isArray(p)) return;
    ['goal-x', 'goal-y', 'goal-z'].forEach((id, i) => ($(id).value = p[i].toFixed(4)));
    preview.outdated('goal', 'The goal form changed since this preview: press Preview again.');
  });

  $('btn-cancel-active').addEventListener('click', () => {
    const latest = state();
    if (latest && latest.active_goal != null) cancelGoal(latest.active_goal);
  });

  $('btn-stop').addEventListener('click', async () => {
    const r = await run('stop', {}, 'Stop');
    if (r && r.status < 300) log('Stop: every goal canceled, holding where the reflector comes to rest.', 'ok');
    refresh();
  });

  $('btn-quick-stop').addEventListener('click', async () => {
    const r = await run('stop', { quick: true }, 'Quick stop');
    if (r && r.status < 300) log('Quick stop: every goal canceled, the drives brake and hold the cables; Recover takes over.', 'ok');
    refresh();
  });

  $('btn-recover').addEventListener('click', async () => {
    const r = await run('recover', {}, 'Recover');
    if (r && r.status < 300) log('Recover accepted.', 'ok');
  });

  setInterval(refresh, POLL_MS);
  return { refresh, render: renderActiveGoal, sendGoal };
}
