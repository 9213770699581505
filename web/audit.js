// The role of this tab's token (GET /api/whoami) and the audit panel (GET /api/audit).
//
// A viewer's token may read and stream but not change anything: the page marks
// <body data-role="viewer">, and style.css hides every element of class
// `op-only` (the commands, Stop, the gains' buttons, the audit panel). The
// audit panel polls GET /api/audit?since=ID every 2 s for the operator and
// shows the newest 50 records, newest first.
import { rest, errorMessage } from './link.js';

const $ = (id) => document.getElementById(id);
const SHOWN = 50;
let records = [];
let lastId = 0;
let role = '';
let timer = null;

/** Asks the server which role this tab's token has and shows the page for it. */
export async function refreshRole() {
  try {
    const r = await rest('GET', '/api/whoami');
    if (r.status !== 200 || !r.body || typeof r.body.role !== 'string') return;
    setRole(r.body.role, r.body.token_required === true);
  } catch {
    /* not reachable: asked again on the next connection */
  }
}

function setRole(next, tokenRequired) {
  document.body.dataset.role = next;
  const badge = $('role');
  badge.dataset.role = next;
  badge.textContent = next === 'viewer' ? 'viewer: read only' : next === 'anonymous' && tokenRequired ? 'no operator token' : next;
  badge.title = next === 'viewer' ? 'This token may read and stream; commands are hidden' : '';
  if (next !== role) {
    role = next;
    records = [];
    lastId = 0;
    render();
  }
  if (role === 'operator') {
    if (!timer) timer = setInterval(poll, 2000);
    poll();
  } else {
    if (timer) clearInterval(timer);
    timer = null;
    setNote(role === 'viewer' ? '' : 'The audit is the operator\'s: save the operator token below.');
  }
}

let inFlight = false;
async function poll() {
  if (inFlight || role !== 'operator') return;
  inFlight = true;
  try {
    for (let page = 0; page < 10; page++) {
      const r = await rest('GET', `/api/audit?since=${lastId}&limit=1000`);
      if (r.status !== 200 || !Array.isArray(r.body)) {
        setNote(`audit: ${errorMessage(r)}`);
        return;
      }
      setNote('');
      for (const a of r.body) {
        if (a && Number.isFinite(a.id) && a.id > lastId) {
          lastId = a.id;
          records.push(a);
        }
      }
      if (records.length > SHOWN) records = records.slice(-SHOWN);
      if (r.body.length < 1000) break;
    }
    render();
  } catch {
    /* disconnected: the banner says so */
  } finally {
    inFlight = false;
  }
}

function setNote(text) {
  const n = $('audit-note');
  n.hidden = !text;
  n.textContent = text;
}

/** One cell's text. */
function td(text, cls) {
  const c = document.createElement('td');
  if (cls) c.className = cls;
  c.textContent = text;
  return c;
}

/** "2026-12-20T10:58:03.095Z" as local time of day, the full time in the title. */
function timeOfDay(t) {
  const d = new Date(t);
  return Number.isNaN(d.getTime()) ? String(t) : d.toLocaleTimeString();
}

function render() {
  const body = $('audit-body');
  if (!records.length) {
    body.innerHTML = '<tr class="empty"><td colspan="6">nothing recorded yet</td></tr>';
    return;
  }
  const rows = records.slice().reverse().map((a) => {
    const tr = document.createElement('tr');
    tr.dataset.auditId = String(a.id);
    tr.dataset.testid = `audit-row-${a.id}`;
    tr.dataset.status = String(a.status);
    tr.classList.toggle('refused', a.status >= 400);
    const t = td(timeOfDay(a.time), 'num');
    t.title = a.time;
    tr.append(t, td(String(a.role)), td(`${a.method} ${a.path}`), td(String(a.status), 'num'), td(String(a.summary)), td(String(a.remote), 'muted'));
    return tr;
  });
  body.replaceChildren(...rows);
}
